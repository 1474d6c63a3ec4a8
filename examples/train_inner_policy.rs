//! Synthetic closing trajectories → an inner policy (tiny preset) → closed-loop replay through
//! the clutch executor with temporal ensembling.
//!
//! Five demonstrations close a 20-joint hand at different speeds and to different depths (as if
//! meeting objects of different sizes); efforts rise near the end. The trained policy is then run
//! closed loop: each cycle the "measured" state is what the previous command produced (a perfect
//! position servo), and the example prints how far the executed commands stay from the closest
//! demonstration.
//!
//! Run: `cargo run --release --example train_inner_policy`

use candle_core::Device;
use nestdex::act::{InnerPolicy, Preset, SkillInfo, TrainConfig, train_inner};
use nestdex::clutch::{ClutchExecutor, ClutchMap, Event, ExecutorConfig, SkillSlot};
use nestdex::core::{ClutchReading, SkillId};
use nestdex::data::{Episode, Signal};
use nestdex::ensemble::TemporalEnsembler;
use nestdex_act::InnerTraining;

const DOF: usize = 20;

fn demo(len: usize, depth: f64) -> Episode {
    let q = Signal::from_fn(len, DOF, |t, j| {
        let s = t as f64 / (len - 1) as f64;
        0.1 + depth * (0.4 + 0.04 * j as f64) * (0.5 - 0.5 * (std::f64::consts::PI * s).cos())
    });
    let e = Signal::from_fn(len, DOF, |t, _| {
        (t as f64 / len as f64 - 0.75).max(0.0) * 4.0
    });
    Episode::skill_demo((0..len).map(|t| t as f64 / 100.0).collect(), q, e)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let demos: Vec<Episode> = [(80, 0.8), (90, 0.9), (100, 1.0), (85, 1.1), (95, 1.2)]
        .iter()
        .map(|&(len, depth)| demo(len, depth))
        .collect();
    let out = std::env::temp_dir().join("nestdex-example-inner-policy");
    let _ = std::fs::remove_dir_all(&out);
    let preset = Preset::tiny();
    let train = TrainConfig {
        steps: 500,
        lr: 2e-3,
        ..preset.inner_train.clone()
    };
    let skill = SkillInfo {
        name: "grasp".into(),
        description: "close the hand".into(),
        joint_names: vec![],
    };
    let (h, horizon) = (10, 10);
    println!(
        "training the tiny inner policy on {} demonstrations …",
        demos.len()
    );
    let report = train_inner(
        &demos,
        &InnerTraining {
            pair: 0,
            skill: &skill,
            transformer: &preset.transformer,
            history: h,
            horizon,
            train: &train,
            device: &Device::Cpu,
            out: &out,
            progress: true,
            options: &Default::default(),
        },
    )?;
    println!(
        "L1 loss (normalised) {:.3} → {:.3} in {} steps, {:.0} samples/s",
        report.initial_loss, report.final_loss, report.steps, report.samples_per_second
    );

    let policy = InnerPolicy::load(&out, &Device::Cpu)?;
    let spec = policy.skill().clone();
    println!(
        "skill '{}': T_max = {}, start posture[0] = {:.3}",
        spec.name, spec.t_max, spec.start_posture[0]
    );
    let slot = SkillSlot {
        ensembler: TemporalEnsembler::new(horizon, DOF, 0.01)?,
        policy,
        spec: spec.clone(),
    };
    let mut ex = ClutchExecutor::new(
        ExecutorConfig::new(ClutchMap::new(0.0, 1.0)?),
        vec![slot],
        SkillId(0),
    )?;
    let mut q = spec.start_posture.clone();
    let mut effort = vec![0.0; DOF];
    let mut trace = Vec::new();
    for _ in 0..spec.t_max + h + 5 {
        let step = ex.step(ClutchReading(1.0), &q, &effort)?;
        if step.event == Event::Forward {
            trace.push(step.command.to_vec());
        }
        q.copy_from_slice(step.command);
        let s = step.index.get() as f64 / (spec.t_max - 1) as f64;
        effort
            .iter_mut()
            .for_each(|e| *e = (s - 0.75).max(0.0) * 4.0);
    }
    // Distance from the executed trajectory's end to the demonstrations' closed postures.
    let end = trace.last().ok_or("no forward step")?;
    println!(
        "\nexecuted {} forward steps; final posture vs each demonstration's last posture:",
        trace.len()
    );
    for (k, d) in demos.iter().enumerate() {
        let last = d.pairs[0].hand_q.row(d.len() - 1);
        let err = end
            .iter()
            .zip(last)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        println!("  demo {k}: max joint difference {err:.3} rad");
    }
    Ok(())
}
