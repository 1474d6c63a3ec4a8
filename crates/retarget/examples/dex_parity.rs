//! nestdex's vector retargeting beside dex-retargeting on the recorded human sequence.
//!
//! Reads the fixtures `benches/peers/retarget_dex.py` writes (one JSON file per dex-retargeting
//! config: its solution, objective and solve time at every frame), retargets the same frames
//! with the same config (filter off, warm-started from and smoothed towards the previous
//! solution, as dex-retargeting does) and prints one JSON line per config: the per-frame solve
//! times of both and their ratio, both mean objectives (Eq. 3 in nestdex's units;
//! dex-retargeting's solutions scored with its own previous solution as the smoothness
//! reference), iterations, and how closely the Rust objective reproduces the value NLopt
//! reported at dex-retargeting's solutions. `benches/peers/retarget.sh` runs the peer and this
//! back to back.
//!
//! ```sh
//! cargo run --release -p nestdex-retarget --example dex_parity -- \
//!     crates/retarget/tests/fixtures/dex ../shared [REPEATS [RELATIVE_TOLERANCE]]
//! ```
//!
//! Each frame's time is the best of REPEATS passes over the sequence (default 5);
//! RELATIVE_TOLERANCE overrides [`nestdex_retarget::SolverSettings::relative_tolerance`].

#[path = "../tests/integration/dex_fixture.rs"]
mod dex_fixture;

use std::path::PathBuf;
use std::time::Instant;

use dex_fixture::{load, mean, per_frame_from_dex, run_ours, score_dex};

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(
        args.next()
            .unwrap_or("crates/retarget/tests/fixtures/dex".into()),
    );
    let shared = PathBuf::from(args.next().unwrap_or("../shared".into()));
    let repeats: usize = args.next().map_or(Ok(5), |s| s.parse())?;
    let relative_tolerance: Option<f64> = args.next().map(|s| s.parse()).transpose()?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    for f in files {
        let case = load(&f, &shared);
        let mut settings = nestdex_retarget::SolverSettings::default();
        if let Some(r) = relative_tolerance {
            settings.relative_tolerance = r;
        }
        let solver = case.solver.clone().with_settings(settings);
        let dex = score_dex(&case);
        let n = case.human.len();
        let mut seconds = vec![f64::INFINITY; n];
        let mut ours = None;
        for _ in 0..repeats.max(1) {
            ours = Some(run_ours(&case, &solver, |t, solve| {
                let t0 = Instant::now();
                solve();
                seconds[t] = seconds[t].min(t0.elapsed().as_secs_f64());
            }));
        }
        let ours = ours.unwrap();
        let dex_seconds: Vec<f64> = case.fixture.frames.iter().map(|f| f.seconds).collect();
        let within = ours
            .objective
            .iter()
            .zip(&dex.objective)
            .filter(|(o, d)| **o <= **d * 1.01)
            .count();
        let within_clamped = ours
            .objective
            .iter()
            .zip(&dex.clamped)
            .filter(|(o, d)| **o <= **d * 1.01)
            .count();
        let same_start = per_frame_from_dex(&case, &solver);
        let within_same_start = same_start
            .iter()
            .zip(&dex.clamped)
            .filter(|(o, d)| **o <= **d * 1.01)
            .count();
        let line = serde_json::json!({
            "same_start_mean_objective": mean(&same_start),
            "same_start_frames_within_1pct": within_same_start as f64 / n as f64,
            "dex_clamped_mean_objective": mean(&dex.clamped),
            "frames_within_1pct_of_dex_clamped": within_clamped as f64 / n as f64,
            "config": case.fixture.config,
            "type": case.fixture.kind,
            "frames": n,
            "dex_mean_us": mean(&dex_seconds) * 1e6,
            "dex_median_us": median(&dex_seconds) * 1e6,
            "nestdex_mean_us": mean(&seconds) * 1e6,
            "nestdex_median_us": median(&seconds) * 1e6,
            "ratio_mean": mean(&dex_seconds) / mean(&seconds),
            "ratio_median": median(&dex_seconds) / median(&seconds),
            "dex_mean_objective": mean(&dex.objective),
            "nestdex_mean_objective": mean(&ours.objective),
            "frames_within_1pct_of_dex": within as f64 / n as f64,
            "mean_iterations": ours.iterations as f64 / n as f64,
            "unconverged": ours.unconverged,
            "reproduction_max_relative_error": dex.reproduction_max_relative_error,
        });
        println!("{line}");
    }
    Ok(())
}
