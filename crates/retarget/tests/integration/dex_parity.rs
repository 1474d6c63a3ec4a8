//! Vector, position and DexPilot retargeting against dex-retargeting 0.5.0 on the recorded
//! 621-frame human sequence, with dex-retargeting's own configs for the Wuji, Allegro and LEAP
//! hands (fixtures written by `benches/peers/retarget_dex.py`, filter off).

use std::path::PathBuf;

use crate::dex_fixture::{load, mean, per_frame_from_dex, run_ours, score_dex};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/dex")
        .join(name)
}

/// Share of frames where `ours` is at most 1 % above `dex`.
fn within_one_percent(ours: &[f64], dex: &[f64]) -> f64 {
    let k = ours
        .iter()
        .zip(dex)
        .filter(|(o, d)| **o <= **d * 1.01)
        .count();
    k as f64 / ours.len() as f64
}

fn check(name: &str, kind: &str) {
    let Some(shared) = nestdex_testkit::shared_dir("dex_retargeting_parity") else {
        return;
    };
    let case = load(&fixture(name), &shared);
    assert_eq!(case.fixture.kind, kind, "{name}");
    assert_eq!(case.human.len(), 621);
    // The Rust objective is dex-retargeting's: at its 621 solutions the data term (÷ the loss
    // scale) equals the value NLopt reported (float32 targets and solutions on its side).
    let dex = score_dex(&case);
    assert!(
        dex.reproduction_max_relative_error < 1e-6,
        "{name}: {}",
        dex.reproduction_max_relative_error
    );
    let ours = run_ours(&case, &case.solver, |_, solve| solve());
    // Inside the joint limits at every frame (dex-retargeting's bounds are 1e-3 wider, and its
    // solutions use that margin on most frames).
    for q in &ours.q {
        for (d, v) in case.solver.tree().dofs().iter().zip(q) {
            assert!(*v >= d.lower && *v <= d.upper, "{name}: {} = {v}", d.name);
        }
    }
    // Each frame from the same start (dex-retargeting's previous solution, clamped into the
    // limits, as warm start and smoothness reference): on average at most dex-retargeting's
    // objective there, and within 1 % of it on nearly every frame.
    let same = per_frame_from_dex(&case, &case.solver);
    let (s, c) = (mean(&same), mean(&dex.clamped));
    assert!(s <= c, "{name}: same-start mean objective {s} against {c}");
    let w = within_one_percent(&same, &dex.clamped);
    assert!(
        w >= 0.99,
        "{name}: {w} of the frames within 1 % from the same start"
    );
    // Along each solver's own trajectory (each frame smoothed towards that solver's previous
    // solution) the mean objective is no more than 0.1 % above dex-retargeting's (on the
    // Allegro DexPilot config the trajectories part after a fast hand motion at frame 78 and
    // this one is 0.09 % above for 15 frames' sake; every other config is below).
    let (o, d) = (mean(&ours.objective), mean(&dex.objective));
    assert!(
        o <= d * 1.001,
        "{name}: mean objective {o} against dex-retargeting's {d}"
    );
    // Few frames run to the iteration limit (on the Allegro vector config 8 of 621 creep on by
    // a few millionths of the objective per Gauss–Newton step), and a frame takes few.
    assert!(
        ours.unconverged <= 12,
        "{name}: {} frames at the limit",
        ours.unconverged
    );
    let it = ours.iterations as f64 / 621.0;
    assert!(it < 12.0, "{name}: {it} iterations per frame");
}

#[test]
fn vector_retargeting_matches_dex_retargeting() {
    for name in [
        "wuji_hand_right.json",
        "allegro_hand_right.json",
        "leap_hand_right.json",
    ] {
        check(name, "vector");
    }
}

#[test]
fn position_retargeting_matches_dex_retargeting() {
    for name in [
        "allegro_hand_right_position.json",
        "leap_hand_right_position.json",
    ] {
        check(name, "position");
    }
}

#[test]
fn dexpilot_retargeting_matches_dex_retargeting() {
    for name in [
        "allegro_hand_right_dexpilot.json",
        "leap_hand_right_dexpilot.json",
    ] {
        check(name, "dexpilot");
    }
}
