//! Temporal ensembling (Eq. 2) on a noisy chunk policy, against executing the first action of
//! each chunk.
//!
//! A "policy" predicts a smooth closing trajectory q(t) = 1 − e^(−t/τ) for one joint, but each
//! chunk carries its own random offset (as a learned policy's chunks disagree slightly). The
//! example prints the executed commands of both ensemblers and their roughness (mean squared
//! second difference): ensembling averages the disagreeing chunks into a smoother command.
//!
//! Run: `cargo run --example temporal_ensembling`

use nestdex::core::{ActionChunk, Ensembler};
use nestdex::ensemble::{DEFAULT_M, FirstAction, TemporalEnsembler};

fn target(t: usize) -> f64 {
    1.0 - (-(t as f64) / 25.0).exp()
}

/// A small deterministic pseudo-random number in [-1, 1).
fn noise(k: usize) -> f64 {
    let x = (k as f64 * 12.9898).sin() * 43_758.545_3;
    2.0 * (x - x.floor()) - 1.0
}

fn run<E: Ensembler>(mut ens: E, horizon: usize, steps: usize) -> Vec<f64> {
    let mut chunk = ActionChunk::zeros(horizon, 1);
    let mut out = [0.0];
    let mut executed = Vec::with_capacity(steps);
    for k in 0..steps {
        let offset = 0.02 * noise(k);
        for i in 0..horizon {
            chunk.row_mut(i)[0] = target(k + 1 + i) + offset;
        }
        ens.add(&chunk).expect("chunk shape matches");
        ens.next(&mut out)
            .expect("a prediction covers the next index");
        executed.push(out[0]);
    }
    executed
}

fn roughness(x: &[f64]) -> f64 {
    let n = x.len().saturating_sub(2).max(1);
    x.windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2))
        .sum::<f64>()
        / n as f64
}

fn main() -> Result<(), nestdex::core::Error> {
    let (horizon, steps) = (30, 120);
    let ensembled = run(
        TemporalEnsembler::new(horizon, 1, DEFAULT_M)?,
        horizon,
        steps,
    );
    let first = run(FirstAction::new(horizon, 1)?, horizon, steps);
    println!("index   target   first-action   ensembled (m = {DEFAULT_M})");
    for k in (0..steps).step_by(10) {
        println!(
            "{:5}   {:.4}   {:.4}         {:.4}",
            k + 1,
            target(k + 1),
            first[k],
            ensembled[k]
        );
    }
    let (rf, re) = (roughness(&first), roughness(&ensembled));
    println!("\nroughness (mean squared second difference):");
    println!("  first action of each chunk: {rf:.3e}");
    println!(
        "  temporal ensemble:          {re:.3e}  ({:.1}× smoother)",
        rf / re
    );
    Ok(())
}
