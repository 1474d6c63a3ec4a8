//! Hand-written scenarios: a hesitating operator, a full reversal, reselection, bad input.

use crate::common;

use crate::common::{TracePolicy, spec, trace_executor};
use nestdex_clutch::{ClutchExecutor, ClutchMap, Event, ExecutorConfig, ReplayPolicy, SkillSlot};
use nestdex_core::{
    ActionChunk, ChunkPolicy, ClutchReading, Error, ExecIndex, Observation, SkillId,
};
use nestdex_ensemble::{FirstAction, TemporalEnsembler};

fn replay_executor(t_max: usize, h: usize) -> ClutchExecutor<ReplayPolicy, FirstAction> {
    let demo: Vec<Vec<f64>> = (0..t_max)
        .map(|i| vec![i as f64, 10.0 * i as f64])
        .collect();
    let slot = SkillSlot {
        spec: spec("grasp", 2, t_max, h, 5, 0.0),
        policy: ReplayPolicy::new(&demo, 5).unwrap(),
        ensembler: FirstAction::new(5, 2).unwrap(),
    };
    let cfg = ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap());
    ClutchExecutor::new(cfg, vec![slot], SkillId(0)).unwrap()
}

#[test]
fn hesitation_and_full_reversal_trace() {
    // T_max = 11: progress 0.1 per index. Squeeze to 0.5, hesitate, go to the end, release.
    let mut ex = replay_executor(11, 1);
    let mut profile = vec![0.0];
    profile.extend(std::iter::repeat_n(0.5, 7)); // 5 forward steps, then 2 holds
    profile.extend(std::iter::repeat_n(1.0, 7)); // 5 forward, 1 at-end... (6th cycle at end)
    profile.extend(std::iter::repeat_n(0.0, 12)); // 10 backward (last is the reselect), holds
    let mut trace = Vec::new();
    for c in profile {
        let s = ex.step(ClutchReading(c), &[0.0, 0.0], &[0.0, 0.0]).unwrap();
        trace.push((s.index.get(), s.event, s.command[0]));
    }
    let idx: Vec<usize> = trace.iter().map(|t| t.0).collect();
    assert_eq!(
        idx,
        [
            0, 1, 2, 3, 4, 5, 5, 5, 6, 7, 8, 9, 10, 10, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0, 0, 0
        ]
    );
    use Event::*;
    let ev: Vec<Event> = trace.iter().map(|t| t.1).collect();
    assert_eq!(ev[0], Reselect);
    assert_eq!(&ev[1..6], &[Forward; 5]);
    assert_eq!(&ev[6..8], &[Hold, Hold]);
    assert_eq!(&ev[13..15], &[AtEnd, AtEnd]);
    assert_eq!(&ev[15..24], &[Backward; 9]);
    assert_eq!(ev[24], Reselect);
    assert_eq!(&ev[25..], &[AtStart, AtStart]);
    // The replay policy's chunk made at k starts with demo[k + 1]: command at r is demo[r].
    for (r, _, cmd) in &trace {
        assert_eq!(*cmd, *r as f64);
    }
}

#[test]
fn first_forward_step_waits_for_h_states() {
    let mut ex = replay_executor(11, 3);
    let events: Vec<Event> = (0..5)
        .map(|_| {
            ex.step(ClutchReading(1.0), &[0.0; 2], &[0.0; 2])
                .unwrap()
                .event
        })
        .collect();
    assert_eq!(
        events,
        [
            Event::Reselect,
            Event::Waiting,
            Event::Forward,
            Event::Forward,
            Event::Forward
        ]
    );
}

#[test]
fn forward_can_be_gated() {
    let mut ex = replay_executor(11, 1);
    ex.set_forward_enabled(false);
    for _ in 0..3 {
        ex.step(ClutchReading(1.0), &[0.0; 2], &[0.0; 2]).unwrap();
    }
    assert_eq!(ex.index(), ExecIndex(0));
    ex.set_forward_enabled(true);
    assert_eq!(
        ex.step(ClutchReading(1.0), &[0.0; 2], &[0.0; 2])
            .unwrap()
            .event,
        Event::Forward
    );
}

#[test]
fn reselection_only_at_zero_and_starts_a_new_buffer() {
    let mut ex = trace_executor(2, 10, 1, 4, 0.01, 0.0);
    let z = [0.0, 0.0];
    assert_eq!(
        ex.step(ClutchReading(0.0), &z, &z).unwrap().event,
        Event::Reselect
    );
    for _ in 0..4 {
        ex.step(ClutchReading(1.0), &z, &z).unwrap();
    }
    assert_eq!(ex.index(), ExecIndex(4));
    let e = ex.select(SkillId(1)).unwrap_err();
    assert!(e.to_string().contains("only at execution index 0"), "{e}");
    assert!(matches!(ex.select(SkillId(7)), Err(Error::Unknown { .. })));
    for _ in 0..4 {
        ex.step(ClutchReading(0.0), &z, &z).unwrap();
    }
    assert!(ex.can_select());
    ex.select(SkillId(1)).unwrap();
    assert_eq!(ex.active_skill(), SkillId(1));
    assert_eq!(ex.current_command(), &[-0.5, -0.5]); // skill b's start posture
    assert_eq!(ex.buffer_len(), 1);
    // The new skill's first forward command comes from its own first chunk only.
    let s = ex.step(ClutchReading(1.0), &z, &z).unwrap();
    assert_eq!(s.event, Event::Forward);
    let want = common::value(2, 0, 0, 0);
    assert_eq!(s.command[0], want);
    assert_eq!(ex.slots()[1].policy.queries, vec![0]);
    assert_eq!(ex.slots()[0].policy.queries, vec![0, 1, 2, 3]);
}

#[test]
fn reversal_discards_the_abandoned_predictions() {
    // Forward 6, back 2, forward 1: the command at the resumed index equals the first chunk made
    // after the reversal, row 0, and nothing of the 6 earlier chunks.
    let mut ex = trace_executor(1, 20, 1, 8, 0.01, 0.0);
    let z = [0.0];
    ex.step(ClutchReading(0.0), &z, &z).unwrap();
    let per = 1.0 / 19.0;
    for _ in 0..6 {
        ex.step(ClutchReading(6.0 * per), &z, &z).unwrap();
    }
    for _ in 0..2 {
        ex.step(ClutchReading(4.0 * per), &z, &z).unwrap();
    }
    assert_eq!(ex.index(), ExecIndex(4));
    let s = ex.step(ClutchReading(6.0 * per), &z, &z).unwrap();
    assert_eq!((s.event, s.index), (Event::Forward, ExecIndex(5)));
    assert_eq!(s.command[0], common::value(1, 6, 0, 0));
    assert_eq!(ex.slots()[0].policy.queries, vec![0, 1, 2, 3, 4, 5, 4]);
}

struct NanPolicy;
impl ChunkPolicy for NanPolicy {
    fn horizon(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn predict(&mut self, _: &Observation<'_>, out: &mut ActionChunk) -> nestdex_core::Result<()> {
        out.row_mut(0)[0] = f64::NAN;
        Ok(())
    }
}

#[test]
fn a_non_finite_chunk_never_becomes_a_command() {
    let slot = SkillSlot {
        spec: spec("bad", 1, 5, 1, 2, 0.3),
        policy: NanPolicy,
        ensembler: TemporalEnsembler::new(2, 1, 0.01).unwrap(),
    };
    let cfg = ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap());
    let mut ex = ClutchExecutor::new(cfg, vec![slot], SkillId(0)).unwrap();
    ex.step(ClutchReading(0.0), &[0.0], &[0.0]).unwrap();
    let e = ex.step(ClutchReading(1.0), &[0.0], &[0.0]).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    assert_eq!(ex.index(), ExecIndex(0));
    assert_eq!(ex.current_command(), &[0.3]);
    assert_eq!(ex.buffer_len(), 1);
}

#[test]
fn bad_input_is_an_error_that_changes_nothing() {
    let mut ex = replay_executor(11, 1);
    ex.step(ClutchReading(0.0), &[0.0; 2], &[0.0; 2]).unwrap();
    assert!(
        ex.step(ClutchReading(f64::NAN), &[0.0; 2], &[0.0; 2])
            .is_err()
    );
    assert!(ex.step(ClutchReading(1.0), &[0.0; 3], &[0.0; 2]).is_err());
    let e = ex
        .step(ClutchReading(1.0), &[0.0, f64::NAN], &[0.0; 2])
        .unwrap_err();
    assert!(e.to_string().contains("measured hand positions"), "{e}");
    assert_eq!(ex.history().len(), 1);
    assert_eq!(ex.index(), ExecIndex(0));
}

#[test]
fn construction_checks_the_skills() {
    let cfg = ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap());
    let mk = |dof: usize, horizon: usize| SkillSlot {
        spec: spec("s", dof, 10, 1, horizon, 0.0),
        policy: TracePolicy {
            seed: 0,
            horizon,
            dim: dof,
            queries: vec![],
        },
        ensembler: TemporalEnsembler::new(horizon, dof, 0.01).unwrap(),
    };
    assert!(ClutchExecutor::new(cfg, vec![mk(2, 3), mk(3, 3)], SkillId(0)).is_err());
    assert!(ClutchExecutor::new(cfg, vec![mk(2, 3)], SkillId(1)).is_err());
    let mut bad = mk(2, 3);
    bad.spec.chunk_horizon = 4;
    let e = ClutchExecutor::new(cfg, vec![bad], SkillId(0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("chunks"), "{e}");
    let empty: Vec<SkillSlot<TracePolicy, TemporalEnsembler>> = vec![];
    assert!(ClutchExecutor::new(cfg, empty, SkillId(0)).is_err());
    let mut cfg2 = cfg;
    cfg2.deadband = 1.5;
    assert!(ClutchExecutor::new(cfg2, vec![mk(2, 3)], SkillId(0)).is_err());
}

/// A live source: every query returns (index, query count) in each row.
struct LiveSource {
    queries: usize,
    live: bool,
}

impl ChunkPolicy for LiveSource {
    fn horizon(&self) -> usize {
        3
    }
    fn action_dim(&self) -> usize {
        2
    }
    fn predict(
        &mut self,
        obs: &Observation<'_>,
        out: &mut ActionChunk,
    ) -> nestdex_core::Result<()> {
        self.queries += 1;
        for r in 0..3 {
            out.row_mut(r)
                .copy_from_slice(&[obs.index.get() as f64, self.queries as f64]);
        }
        Ok(())
    }
    fn live(&self) -> bool {
        self.live
    }
}

#[test]
fn a_live_source_is_requeried_while_the_index_holds_or_reverses() {
    let run = |live: bool| {
        let slot = SkillSlot {
            spec: spec("op", 2, 11, 1, 3, 0.0),
            policy: LiveSource { queries: 0, live },
            ensembler: FirstAction::new(3, 2).unwrap(),
        };
        let cfg = ExecutorConfig::new(ClutchMap::new(0.0, 1.0).unwrap());
        let mut ex = ClutchExecutor::new(cfg, vec![slot], SkillId(0)).unwrap();
        // Start-up, 3 forward steps, 3 holds, 1 backward step.
        let profile = [0.0, 0.1, 0.2, 0.3, 0.3, 0.3, 0.3, 0.2];
        profile
            .iter()
            .map(|&c| {
                let s = ex.step(ClutchReading(c), &[0.0, 0.0], &[0.0, 0.0]).unwrap();
                (s.index.get(), s.event, s.command.to_vec())
            })
            .collect::<Vec<_>>()
    };
    let live = run(true);
    let fixed = run(false);
    let events: Vec<Event> = live.iter().map(|t| t.1).collect();
    assert_eq!(events, fixed.iter().map(|t| t.1).collect::<Vec<_>>());
    assert_eq!(&events[4..7], &[Event::Hold; 3]);
    assert_eq!(events[7], Event::Backward);
    // Learned-policy semantics: the holds re-send the buffer row, the reversal the row before.
    assert_eq!(fixed[4].2, fixed[3].2);
    assert_eq!(fixed[6].2, fixed[3].2);
    assert_eq!(fixed[7].2, fixed[2].2);
    // A live source: one query per cycle (start-up cycle included), each cycle's command its
    // newest chunk's first row made at the current index.
    for (cycle, (index, _, command)) in live.iter().enumerate() {
        assert_eq!(command[1], (cycle + 1) as f64, "cycle {cycle}");
        let made_at = if matches!(events[cycle], Event::Forward) {
            index - 1
        } else {
            *index
        };
        assert_eq!(command[0], made_at as f64, "cycle {cycle}");
    }
    assert_eq!(live[7].0, 2);
}
