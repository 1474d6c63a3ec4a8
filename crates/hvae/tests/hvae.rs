//! The H-VAE on synthetic hand commands made of a few postural synergies plus noise.

use candle_core::Device;
use nestdex_core::ActionCodec;
use nestdex_hvae::{DecoderVariance, Hvae, HvaeConfig};
use nestdex_nn::SplitMix64;

/// 20-D commands = mean posture + 3 synergies with random weights + 0.005 rad noise.
fn synergy_commands(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = SplitMix64::new(seed);
    let syn: Vec<Vec<f64>> = (0..3)
        .map(|k| {
            (0..20)
                .map(|j| ((j as f64 + 1.0) * (k as f64 + 1.0) * 0.7).sin() * 0.4)
                .collect()
        })
        .collect();
    let mut out = Vec::with_capacity(n * 20);
    for _ in 0..n {
        let w: Vec<f64> = (0..3).map(|_| 2.0 * rng.uniform() - 1.0).collect();
        for j in 0..20 {
            let v = 0.6
                + w.iter().zip(&syn).map(|(wk, s)| wk * s[j]).sum::<f64>()
                + 0.005 * rng.normal();
            out.push(v);
        }
    }
    out
}

#[test]
fn reconstructs_synergy_commands_through_ten_latents() {
    let dev = Device::Cpu;
    let train = synergy_commands(4000, 1);
    let test = synergy_commands(200, 2);
    // Held-out commands: encode (posterior mean) → decode; RMS error in rad.
    let held_out_rms = |vae: &Hvae| {
        let z = vae.encode_batch(&test).unwrap();
        assert_eq!(z.len(), 200 * 10);
        let back = vae.decode_batch(&z).unwrap();
        (test
            .iter()
            .zip(&back)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            / test.len() as f64)
            .sqrt()
    };
    // With a unit-variance decoder (every detail finer than a joint's standard deviation is
    // "noise"), a weak KL term (β = 0.01) reconstructs within 0.03 rad RMS (the commands span
    // about ±0.8 rad), while β = 1 trades reconstruction for a smaller KL: within 0.1 rad,
    // worse than the weak run, with less KL and fewer latent dimensions in use.
    let unit = |kl_weight| HvaeConfig {
        epochs: 40,
        batch: 256,
        kl_weight,
        decoder_variance: DecoderVariance::Unit,
        ..HvaeConfig::default()
    };
    let (weak_vae, weak_report) = Hvae::train(&train, &unit(0.01), &dev, false).unwrap();
    let weak_rms = held_out_rms(&weak_vae);
    assert!(
        weak_rms < 0.03,
        "held-out RMS reconstruction error {weak_rms} rad"
    );
    let (unit_vae, unit_report) = Hvae::train(&train, &unit(1.0), &dev, false).unwrap();
    let unit_rms = held_out_rms(&unit_vae);
    assert!(
        unit_rms < 0.1 && unit_rms > weak_rms,
        "β = 1: {unit_rms} rad, β = 0.01: {weak_rms} rad"
    );
    assert!(
        unit_report.final_kl < weak_report.final_kl,
        "KL β = 1: {}, β = 0.01: {}",
        unit_report.final_kl,
        weak_report.final_kl
    );
    assert_eq!(unit_report.decoder_std, 1.0);
    // The default: β = 1 with a learned decoder variance (the original VAE's Gaussian
    // decoder). Over enough steps for the variance to shrink towards the reconstruction
    // error (smaller batches), the reconstruction beats the unit-variance one at the same β.
    let cfg = HvaeConfig {
        epochs: 40,
        batch: 64,
        ..HvaeConfig::default()
    };
    assert_eq!(cfg.decoder_variance, DecoderVariance::Learned);
    let (vae, report) = Hvae::train(&train, &cfg, &dev, false).unwrap();
    assert!(
        report.final_recon < 0.2 * report.initial_recon,
        "{report:?}"
    );
    let rms = held_out_rms(&vae);
    assert!(
        rms < 0.5 * unit_rms,
        "learned: {rms} rad, unit: {unit_rms} rad"
    );
    assert!(report.decoder_std < 0.5, "{report:?}");
    // The three synergies, each in a latent dimension of its own.
    assert!((3..=4).contains(&report.active_latents), "{report:?}");
    let z = vae.encode_batch(&test).unwrap();

    // ActionCodec on one command matches the batch path; save → load is exact.
    let mut zl = [0.0; 10];
    vae.encode(&test[..20], &mut zl).unwrap();
    // (f32 matrix products of different batch sizes round differently.)
    assert!(zl.iter().zip(&z[..10]).all(|(a, b)| (a - b).abs() < 1e-5));
    let dir = std::env::temp_dir().join(format!("nestdex-hvae-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    vae.save(&dir).unwrap();
    let loaded = Hvae::load(&dir, &dev).unwrap();
    let mut c1 = [0.0; 20];
    let mut c2 = [0.0; 20];
    vae.decode(&zl, &mut c1).unwrap();
    loaded.decode(&zl, &mut c2).unwrap();
    assert_eq!(c1, c2);
    // Bad inputs are errors.
    assert!(vae.encode(&test[..19], &mut zl).is_err());
    let mut nan = test[..20].to_vec();
    nan[3] = f64::NAN;
    assert!(vae.encode(&nan, &mut zl).is_err());
    // A checkpoint whose model lacks a tensor (written whole, so it passes the manifest's
    // checks) names the tensor.
    let ck = nestdex_nn::Checkpoint::open(&dir).unwrap();
    let mut t = ck.load_tensors(nestdex_hvae::MODEL_FILE, &dev).unwrap();
    t.remove("mu.weight");
    let mut w = nestdex_nn::CheckpointWriter::new(&dir, nestdex_hvae::KIND, ck.step().unwrap());
    w.tensors(nestdex_hvae::MODEL_FILE, &t).unwrap();
    for f in [nestdex_hvae::CONFIG_FILE, nestdex_hvae::STATS_FILE] {
        w.bytes(f, ck.read(f).unwrap());
    }
    w.commit().unwrap();
    let e = Hvae::load(&dir, &dev).unwrap_err().to_string();
    assert!(e.contains("mu.weight"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A configuration written before the decoder variance was a setting reads as the unit
/// variance it was trained with; an unknown variance name is refused.
#[test]
fn older_configs_read_as_a_unit_variance_decoder() {
    let old = r#"{"command_dim": 20, "latent_dim": 10, "hidden": [128, 64], "kl_weight": 1.0,
        "epochs": 100, "batch": 512, "lr": 0.001, "seed": 0}"#;
    let cfg: HvaeConfig = serde_json::from_str(old).unwrap();
    assert_eq!(cfg.decoder_variance, DecoderVariance::Unit);
    let bad = old.replace("\"seed\": 0", "\"seed\": 0, \"decoder_variance\": \"wide\"");
    let e = serde_json::from_str::<HvaeConfig>(&bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("wide"), "{e}");
}

#[test]
fn a_stop_request_ends_training_after_the_current_epoch_and_the_model_saves() {
    let dev = Device::Cpu;
    let train = synergy_commands(500, 3);
    let cfg = HvaeConfig {
        epochs: 3,
        batch: 128,
        ..HvaeConfig::default()
    };
    let stop = nestdex_core::StopFlag::new();
    stop.request();
    let (_, r) = Hvae::train_with(&train, &cfg, &dev, false, Some(&stop)).unwrap();
    assert_eq!((r.epochs, r.interrupted), (0, true));
    let idle = nestdex_core::StopFlag::new();
    let (_, r) = Hvae::train_with(&train, &cfg, &dev, false, Some(&idle)).unwrap();
    assert_eq!((r.epochs, r.interrupted), (3, false));
    // Requested from another thread while a long run trains (as a signal handler would).
    let long = HvaeConfig {
        epochs: 1_000_000,
        ..cfg
    };
    let stop = nestdex_core::StopFlag::new();
    let handler = stop.clone();
    let t = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(300));
        handler.request();
    });
    let (vae, r) = Hvae::train_with(&train, &long, &dev, false, Some(&stop)).unwrap();
    t.join().unwrap();
    assert!(r.interrupted && r.epochs < 1_000_000, "{r:?}");
    if r.epochs > 0 {
        assert!(r.final_recon.is_finite());
        let dir = std::env::temp_dir().join(format!("nestdex-hvae-stop-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        vae.save(&dir).unwrap();
        // The checkpoint records the epochs actually trained.
        let ck = nestdex_nn::Checkpoint::open(&dir).unwrap();
        assert_eq!(ck.step(), Some(r.epochs));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
