//! Retarget a recorded human hand sequence onto the project's 20-DoF hand and print the fit and
//! the solve time.
//!
//! Run: `cargo run --release --example retarget_sequence [-- FRAMES.csv]`
//!
//! FRAMES.csv has the header `frame,x0,y0,z0,…,x20,y20,z20` (wrist-frame MediaPipe landmarks in
//! metres). The default is the recorded sequence `../shared/data/human_hand_right_621.csv`.

use nestdex::kinematics::robots;
use nestdex::retarget::landmarks::{Landmark, landmarks_from_flat};
use nestdex::retarget::{RetargetConfig, SequenceRetargeter};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "../shared/data/human_hand_right_621.csv".into());
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("{path}: {e} (pass a landmark CSV as the first argument)"))?;
    let config = RetargetConfig::builtin_hand();
    let solver = config.build(robots::hand())?;
    let names: Vec<String> = solver.tree().dof_names().map(String::from).collect();
    let mut seq = SequenceRetargeter::new(solver, config.filter_alpha());
    let mut first_last = Vec::new();
    for (i, line) in text.lines().skip(1).enumerate() {
        let values: Vec<f64> = line
            .split(',')
            .skip(1)
            .map(|c| c.trim().parse().unwrap_or(f64::NAN))
            .collect();
        let lm = landmarks_from_flat(&values);
        seq.step(lm.as_ref())?;
        if i == 0 {
            first_last.push(seq.output().to_vec());
        }
    }
    first_last.push(seq.output().to_vec());
    let s = seq.stats();
    println!(
        "{path}: {} frames, {} solved, {} skipped",
        s.frames, s.solved, s.skipped
    );
    println!(
        "mean key-vector error {:.2} mm (α = {}, δ = {} m, β = {:.2e})",
        s.mean_error().unwrap_or(f64::NAN) * 1e3,
        config.scaling_factor,
        config.huber(),
        config.beta()
    );
    println!(
        "solve time per frame: median {:.1} µs, p99 {:.1} µs",
        s.solve_time_percentile(50.0).unwrap_or(f64::NAN) * 1e6,
        s.solve_time_percentile(99.0).unwrap_or(f64::NAN) * 1e6
    );
    println!("\njoint              first frame   last frame   (rad)");
    for (j, name) in names.iter().enumerate() {
        println!(
            "{name:<16} {:>12.3} {:>12.3}",
            first_last[0][j], first_last[1][j]
        );
    }
    println!(
        "\nkey vectors: palm → (PIP, DIP, tip) per finger against human landmarks, e.g. {} → {}",
        Landmark::Wrist.mediapipe_name(),
        Landmark::IndexTip.mediapipe_name()
    );
    Ok(())
}
