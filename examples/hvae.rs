//! Fit the hand-action VAE to synthetic hand commands built from postural synergies, then
//! encode, decode and report the reconstruction error.
//!
//! Run: `cargo run --release --example hvae [-- COMMANDS EPOCHS]` (default 10 000 and 50; the
//! benchmark in docs/benchmarks.md is `-- 100000 100`, the paper's 100 epochs).

use candle_core::Device;
use nestdex::core::ActionCodec;
use nestdex::hvae::{Hvae, HvaeConfig};
use nestdex::nn::SplitMix64;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // 20-D commands: a mean posture plus 3 synergies with random weights, plus 5 mrad noise.
    let mut rng = SplitMix64::new(7);
    let synergy = |k: usize, j: usize| ((j as f64 + 1.0) * (k as f64 + 1.0) * 0.7).sin() * 0.4;
    let sample = |rng: &mut SplitMix64| -> Vec<f64> {
        let w: Vec<f64> = (0..3).map(|_| 2.0 * rng.uniform() - 1.0).collect();
        (0..20)
            .map(|j| 0.6 + (0..3).map(|k| w[k] * synergy(k, j)).sum::<f64>() + 0.005 * rng.normal())
            .collect()
    };
    let mut args = std::env::args().skip(1).map(|a| a.parse::<usize>());
    let n = args.next().transpose()?.unwrap_or(10_000);
    let epochs = args.next().transpose()?.unwrap_or(50);
    let train: Vec<f64> = (0..n).flat_map(|_| sample(&mut rng)).collect();
    let cfg = HvaeConfig {
        epochs,
        ..HvaeConfig::default()
    };
    println!(
        "training the H-VAE (20 → 10 → 20, hidden [128, 64]) on {n} commands for {epochs} epochs …"
    );
    let (vae, report) = Hvae::train(&train, &cfg, &Device::Cpu, true)?;
    println!(
        "reconstruction MSE (standardised) {:.4} → {:.4}, KL {:.3}, {:.1} s",
        report.initial_recon, report.final_recon, report.final_kl, report.seconds
    );
    let test = sample(&mut rng);
    let mut z = vec![0.0; vae.latent_dim()];
    vae.encode(&test, &mut z)?;
    let mut back = vec![0.0; 20];
    vae.decode(&z, &mut back)?;
    let rms = (test
        .iter()
        .zip(&back)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        / 20.0)
        .sqrt();
    println!("\nheld-out command → latent (posterior mean) → command: RMS error {rms:.4} rad");
    println!(
        "latent: {}",
        z.iter()
            .map(|v| format!("{v:+.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    Ok(())
}
