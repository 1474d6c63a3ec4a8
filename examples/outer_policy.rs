//! A tiny visuomotor outer policy on synthetic wrist images: a red square's position in the
//! image says where the arm should go. Trains on four episodes, then queries the policy with
//! each image.
//!
//! Run: `cargo run --release --example outer_policy`

use candle_core::Device;
use nestdex::act::{OuterPolicy, Preset, TrainConfig, train_outer};
use nestdex::core::ImageView;
use nestdex::data::{
    CameraDescription, CameraFrames, DatasetDescription, Episode, PairDescription, PairRecord,
    Signal,
};
use nestdex_act::OuterTraining;

const S: usize = 32;

fn image(cx: usize) -> Vec<u8> {
    let mut px = vec![30u8; S * S * 3];
    for y in 10..22 {
        for x in cx..cx + 8 {
            px[(y * S + x) * 3] = 240;
        }
    }
    px
}

fn episode(cx: usize, len: usize) -> Episode {
    let target = (cx as f64 - 12.0) / 24.0;
    let zeros = |c| Signal::zeros(len, c);
    let mut pair = PairRecord::new(zeros(20), zeros(20));
    pair.arm_q = Some(zeros(7));
    pair.arm_effort = Some(zeros(7));
    pair.arm_command = Some(Signal::from_fn(len, 7, |_, j| {
        target * (1.0 - 0.1 * j as f64)
    }));
    pair.hand_command = Some(Signal::from_fn(len, 20, |t, _| 0.2 + 0.01 * t as f64));
    pair.hand_command_raw = pair.hand_command.clone();
    let mut frames = CameraFrames::new(S, S);
    for t in 0..len {
        frames.push(t, &image(cx)).expect("frame size matches");
    }
    let mut ep = Episode::skill_demo(
        (0..len).map(|t| t as f64 / 100.0).collect(),
        zeros(20),
        zeros(20),
    );
    ep.pairs = vec![pair];
    ep.cameras.insert("wrist".into(), frames);
    ep
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let desc = DatasetDescription {
        name: "squares".into(),
        control_rate_hz: 100.0,
        pairs: vec![PairDescription {
            name: "right".into(),
            hand_joints: (0..20).map(|j| format!("h{j}")).collect(),
            arm_joints: (0..7).map(|j| format!("a{j}")).collect(),
        }],
        skills: vec![],
        cameras: vec![CameraDescription {
            name: "wrist".into(),
            height: S,
            width: S,
            fps: 100.0,
        }],
        meta: Default::default(),
    };
    let episodes: Vec<Episode> = [2, 8, 16, 22].iter().map(|&cx| episode(cx, 40)).collect();
    let out = std::env::temp_dir().join("nestdex-example-outer-policy");
    let _ = std::fs::remove_dir_all(&out);
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 250,
        batch: 8,
        lr: 2e-3,
        ..preset.outer_train.clone()
    };
    println!(
        "training a tiny outer policy (direct hand commands) on {} episodes …",
        episodes.len()
    );
    let r = train_outer(
        &episodes,
        &OuterTraining {
            description: &desc,
            codec: None,
            transformer: &preset.transformer,
            horizon: 10,
            train: &train,
            device: &Device::Cpu,
            out: &out,
            progress: true,
            options: &Default::default(),
        },
    )?;
    println!(
        "L1 loss {:.3} → {:.3}, {:.0} samples/s",
        r.initial_loss, r.final_loss, r.samples_per_second
    );
    let policy = OuterPolicy::load(&out, &Device::Cpu)?;
    println!("\nsquare x   target arm joint 0   predicted");
    for cx in [2, 8, 16, 22] {
        let px = image(cx);
        let chunk = policy.predict_raw(&[0.0; 54], &[ImageView::new(S, S, &px)?])?;
        println!(
            "{cx:8}   {:+18.3}   {:+9.3}",
            (cx as f64 - 12.0) / 24.0,
            chunk[0]
        );
    }
    Ok(())
}
