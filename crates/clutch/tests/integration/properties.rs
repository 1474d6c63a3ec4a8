//! Property tests of the clutch executor, stated in the paper's words (Section 4.2).

use crate::common::{trace_executor, value};
use nestdex_clutch::{Event, target_index};
use nestdex_core::{ClutchReading, Progress};
use proptest::prelude::*;

/// A clutch profile: a random walk over [-0.2, 1.2] with holds and jumps, so it hesitates,
/// reverses partially and fully, and clips at both ends.
fn profile() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec((0u8..10, -0.3f64..0.3), 1..400).prop_map(|moves| {
        let mut c = 0.0f64;
        moves
            .into_iter()
            .map(|(kind, d)| {
                match kind {
                    0..=3 => {}                                // hold
                    4..=7 => c += d * 0.2,                     // small move
                    8 => c += d * 3.0,                         // jump
                    _ => c = if d > 0.0 { 1.2 } else { -0.2 }, // slam to an end
                }
                c = c.clamp(-0.2, 1.2);
                c
            })
            .collect()
    })
}

/// Eq. 2 over the chunks of the current epoch (chunks made since the last backward step).
fn reference_command(
    epoch: &[(usize, usize)], // (made at index, query number)
    seed: u64,
    horizon: usize,
    dof: usize,
    m: f64,
    t: usize,
) -> Vec<f64> {
    let mut num = vec![0.0; dof];
    let mut den = 0.0;
    let mut i = 0;
    for &(k, q) in epoch {
        if k < t && t <= k + horizon {
            let w = (-m * i as f64).exp();
            i += 1;
            den += w;
            for (j, n) in num.iter_mut().enumerate() {
                *n += w * value(seed, q, t - k - 1, j);
            }
        }
    }
    num.iter().map(|v| v / den).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn executor_invariants(
        clutch in profile(),
        t_max in 1usize..40,
        h in 1usize..5,
        horizon in 1usize..8,
        dof in 1usize..4,
        m in 0.0f64..0.5,
    ) {
        let mut ex = trace_executor(dof, t_max, h, horizon, m, 0.0);
        let mut model: Vec<Vec<f64>> = vec![vec![0.25; dof]]; // the buffer as the paper defines it
        let mut epoch: Vec<(usize, usize)> = Vec::new();
        let mut forwards = 0usize;
        let mut seen = 0usize;
        let mut prev_index = 0usize;
        let mut prev_command = model[0].clone();
        for (t, &c) in clutch.iter().enumerate() {
            let q = vec![0.01 * t as f64; dof];
            let step = ex.step(ClutchReading(c), &q, &q).unwrap();
            seen += 1;
            let r = step.index.get();
            let s = target_index(Progress::clipped(c).unwrap(), t_max).get();
            // r never skips and stays in [0, T_max − 1].
            prop_assert!(r.abs_diff(prev_index) <= 1);
            prop_assert!(r < t_max);
            let command = step.command.to_vec();
            let event = step.event;
            // Eq. 8: r moves towards s by one (first cycle: the start-up reselect holds).
            if t > 0 {
                let want = if s > prev_index && seen >= h { prev_index + 1 }
                    else if s < prev_index { prev_index - 1 } else { prev_index };
                prop_assert_eq!(r, want, "cycle {}: s = {}, r was {}", t, s, prev_index);
            }
            match event {
                Event::Forward => {
                    prop_assert_eq!(r, prev_index + 1);
                    forwards += 1;
                    epoch.push((prev_index, forwards - 1));
                    let want = reference_command(&epoch, 1, horizon, dof, m, r);
                    for j in 0..dof {
                        prop_assert!((command[j] - want[j]).abs() < 1e-12,
                            "forward command at {} uses predictions outside the current epoch", r);
                    }
                    model.push(command.clone());
                }
                Event::Backward | Event::Reselect if r + 1 == prev_index => {
                    // A backward run replays exactly the buffered commands in reverse.
                    model.pop();
                    prop_assert_eq!(&command, model.last().unwrap());
                    prop_assert_eq!(event == Event::Reselect, r == 0);
                    epoch.clear();
                }
                Event::Backward => prop_assert!(false, "backward event without a backward step"),
                _ => {
                    // Hold, at-start, at-end, waiting and the start-up reselect re-send buffer[r].
                    prop_assert_eq!(r, prev_index);
                    prop_assert_eq!(&command, &prev_command);
                    if event == Event::AtStart || event == Event::Reselect { prop_assert_eq!(r, 0); }
                    if event == Event::AtEnd { prop_assert_eq!(r, t_max - 1); }
                    if event == Event::Waiting { prop_assert!(seen < h); }
                }
            }
            // buffer.len() == r + 1 and it holds what the paper's buffer holds.
            prop_assert_eq!(ex.buffer_len(), r + 1);
            prop_assert_eq!(model.len(), r + 1);
            prop_assert_eq!(ex.current_command(), &model[r][..]);
            prev_index = r;
            prev_command = command;
        }
        // The policy is queried exactly once per forward step, at the index it is made at.
        let queries = &ex.slots()[0].policy.queries;
        prop_assert_eq!(queries.len(), forwards);
        prop_assert_eq!(ex.policy_queries() as usize, forwards);
    }

    #[test]
    fn reselect_is_reported_once_per_arrival_at_zero(clutch in profile()) {
        let mut ex = trace_executor(2, 12, 1, 3, 0.01, 0.0);
        let mut prev = 0usize;
        let mut arrivals = 1; // start-up
        let mut reports = 0;
        for &c in &clutch {
            let step = ex.step(ClutchReading(c), &[0.0, 0.0], &[0.0, 0.0]).unwrap();
            let r = step.index.get();
            if r == 0 && prev == 1 { arrivals += 1; }
            if step.event == Event::Reselect { reports += 1; prop_assert_eq!(r, 0); }
            prev = r;
        }
        prop_assert_eq!(reports, arrivals);
    }

    #[test]
    fn deadband_absorbs_one_index_jitter(base in 0.2f64..0.8, jitter in prop::collection::vec(-1i32..=1, 50..200)) {
        // T_max = 101: one index is 0.01 of progress. Jitter of ±1 index around a held clutch (2
        // indices peak to peak) never steps back with a deadband of 0.025, and does without one.
        let t_max = 101;
        let run = |deadband: f64| {
            let mut ex = trace_executor(1, t_max, 1, 4, 0.01, deadband);
            for _ in 0..120 { ex.step(ClutchReading(base), &[0.0], &[0.0]).unwrap(); }
            let mut backs = 0;
            for j in &jitter {
                let e = ex.step(ClutchReading(base + 0.01 * *j as f64), &[0.0], &[0.0]).unwrap().event;
                if e == Event::Backward { backs += 1; }
            }
            backs
        };
        prop_assert_eq!(run(0.025), 0);
        if jitter.contains(&-1) {
            prop_assert!(run(0.0) > 0);
        }
    }
}
