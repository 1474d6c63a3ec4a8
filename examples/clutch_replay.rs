//! The clutch executor driving a replay policy through a clutch profile with hesitation, a
//! partial reversal and a full reversal that triggers reselection.
//!
//! Prints the index trace (clutch, progress, target s_t, current r_t, event) every few cycles and
//! every event change, and the reselection moments.
//!
//! Run: `cargo run --example clutch_replay`

use nestdex::clutch::{ClutchExecutor, ClutchMap, Event, ExecutorConfig, ReplayPolicy, SkillSlot};
use nestdex::core::{ClutchReading, SkillId, SkillSpec};
use nestdex::ensemble::TemporalEnsembler;

/// One clutch reading per 100 Hz cycle: squeeze to 40 %, hesitate, squeeze to the end, back off
/// to 60 %, squeeze again, then release fully.
fn clutch_profile() -> Vec<f64> {
    let mut c = Vec::new();
    let ramp = |c: &mut Vec<f64>, from: f64, to: f64, n: usize| {
        for i in 0..n {
            c.push(from + (to - from) * (i + 1) as f64 / n as f64);
        }
    };
    c.extend(std::iter::repeat_n(0.1, 5)); // at rest (c_start = 0.1)
    ramp(&mut c, 0.1, 0.42, 20); // squeeze to 40 %
    c.extend(std::iter::repeat_n(0.42, 15)); // hesitate
    ramp(&mut c, 0.42, 0.9, 10); // fully squeezed (c_end = 0.9)
    c.extend(std::iter::repeat_n(0.9, 30));
    ramp(&mut c, 0.9, 0.58, 5); // partial reversal to 60 %
    c.extend(std::iter::repeat_n(0.58, 10));
    ramp(&mut c, 0.58, 0.9, 5);
    c.extend(std::iter::repeat_n(0.9, 20));
    ramp(&mut c, 0.9, 0.0, 5); // full release
    c.extend(std::iter::repeat_n(0.0, 60));
    c
}

fn main() -> Result<(), nestdex::core::Error> {
    // A 4-joint "grasp" demonstration of 50 steps: the fingers close along a smooth profile.
    let t_max = 50;
    let demo: Vec<Vec<f64>> = (0..t_max)
        .map(|t| {
            let s = t as f64 / (t_max - 1) as f64;
            let closing = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
            vec![1.2 * closing, 1.0 * closing, 0.8 * closing, 0.2 * closing]
        })
        .collect();
    let horizon = 10;
    let spec = SkillSpec {
        name: "grasp".into(),
        description: "close all fingers around an object".into(),
        start_posture: demo[0].clone(),
        t_max,
        history_len: 3,
        chunk_horizon: horizon,
        joint_names: ["index_mcp", "middle_mcp", "ring_mcp", "thumb_mcp"]
            .map(String::from)
            .to_vec(),
    };
    let slot = SkillSlot {
        spec,
        policy: ReplayPolicy::new(&demo, horizon)?,
        ensembler: TemporalEnsembler::new(horizon, 4, 0.01)?,
    };
    let config = ExecutorConfig::new(ClutchMap::new(0.1, 0.9)?);
    let mut ex = ClutchExecutor::new(config, vec![slot], SkillId(0))?;

    let measured = [0.0; 4];
    println!("cycle  clutch  progress  s_t  r_t  event      command[0]");
    let mut last_event = None;
    let mut reselects = Vec::new();
    for (t, &c) in clutch_profile().iter().enumerate() {
        let step = ex.step(ClutchReading(c), &measured, &measured)?;
        if step.event == Event::Reselect {
            reselects.push(t);
        }
        if Some(step.event) != last_event || t % 10 == 0 {
            println!(
                "{t:5}  {c:6.3}  {:8.3}  {:3}  {:3}  {:<9}  {:.4}",
                step.progress.get(),
                step.target,
                step.index,
                format!("{:?}", step.event),
                step.command[0]
            );
        }
        last_event = Some(step.event);
    }
    println!(
        "\nreselect reported at cycles {reselects:?} (start-up and the full reversal); policy queried {} times",
        ex.policy_queries()
    );
    Ok(())
}
