//! The collection and rollout loops on the kinematic stub's reach task: stop rules, labels and
//! scene seeds in every recording, summaries, injected faults, and rollouts with a policy
//! handed back between episodes.

use nestdex_clutch::{ReplayPolicy, SkillSlot};
use nestdex_copilot::collect::{META_SCENE_SEED, Slot};
use nestdex_copilot::{
    Attempt, AutonomousConfig, CollectDriver, CopilotConfig, Outcome, Platform, RolloutDriver,
    RunSpec, StopRule, Summary, run_copilot, run_rollouts,
};
use nestdex_core::{
    ActionCodec, Blocking, BoxError, IdentityCodec, SelectionService, SkillId, SkillSpec,
};
use nestdex_data::{Episode, META_TASK};
use nestdex_ensemble::EnsembleMode;
use nestdex_hardware::DeviceFactory;
use nestdex_hardware::inject::{FaultSpec, FaultyFactory};
use nestdex_hardware::reach::{ReachSpec, StubReach};
use nestdex_kinematics::robots;
use nestdex_select::ScriptedSelector;

fn reach(seed: u64) -> StubReach {
    let (arm, hand) = (robots::arm(), robots::hand());
    StubReach::new(
        ReachSpec {
            arm_joints: arm.dof_names().map(str::to_string).collect(),
            arm_start: arm.zero_posture(),
            arm_limits: arm.limits(),
            hand_joints: hand.dof_names().map(str::to_string).collect(),
            hand_start: hand.zero_posture(),
            hand_limits: hand.limits(),
        },
        seed,
    )
}

/// One replayed skill that closes every hand joint by 0.4 rad from the start posture.
struct Closing {
    recordings: Vec<Episode>,
    attempts_seen: usize,
    selectors: usize,
}

impl CollectDriver for Closing {
    fn slots(&mut self, _e: usize, _k: usize, _seed: u64) -> Result<Vec<Slot>, BoxError> {
        let hand = robots::hand();
        let start = hand.zero_posture();
        let limits = hand.limits();
        let t_max = 40;
        let demo: Vec<Vec<f64>> = (0..t_max)
            .map(|t| {
                start
                    .iter()
                    .zip(&limits)
                    .map(|(s, (_, hi))| (s + 0.4 * t as f64 / (t_max - 1) as f64).min(*hi))
                    .collect()
            })
            .collect();
        Ok(vec![SkillSlot {
            spec: SkillSpec {
                name: "grasp".into(),
                description: "close".into(),
                start_posture: start,
                t_max,
                history_len: 2,
                chunk_horizon: 5,
                joint_names: vec![],
            },
            policy: Box::new(ReplayPolicy::new(&demo, 5)?),
            ensembler: EnsembleMode::default().build(5, demo[0].len())?,
        }])
    }
    fn selector(
        &mut self,
        _order: &[SkillId],
        _pairs: usize,
    ) -> Result<Box<dyn SelectionService>, BoxError> {
        self.selectors += 1;
        Ok(Box::new(Blocking::new(ScriptedSelector::new(vec![
            SkillId(
                0
            );
            8
        ]))))
    }
    fn episode(&mut self, _e: usize, rec: Option<Episode>, _a: &Attempt) -> Result<(), BoxError> {
        self.attempts_seen += 1;
        self.recordings.extend(rec);
        Ok(())
    }
}

fn closing() -> Closing {
    Closing {
        recordings: vec![],
        attempts_seen: 0,
        selectors: 0,
    }
}

fn spec(stop: StopRule) -> RunSpec {
    RunSpec {
        seed: 3,
        stop: Some(stop),
        ..RunSpec::default()
    }
}

#[test]
fn a_collection_labels_every_recording_and_stops_by_its_rule() {
    let mut platform = reach(5);
    let mut driver = closing();
    let results = run_copilot(
        &mut platform,
        &spec(StopRule::attempts(3)),
        &[SkillId(0)],
        &CopilotConfig::default(),
        &mut driver,
    )
    .unwrap();
    assert_eq!(results.len(), 3);
    assert_eq!(driver.attempts_seen, 3);
    assert_eq!(driver.selectors, 3, "one selector per episode");
    assert!(results.iter().all(Attempt::success), "{results:?}");
    for (e, (ep, a)) in driver.recordings.iter().zip(&results).enumerate() {
        assert_eq!(
            ep.metadata.get(META_TASK).map(String::as_str),
            Some("reach")
        );
        let scene = platform.scene_seed(e as u64);
        assert_eq!(a.scene_seed, scene);
        assert_eq!(ep.metadata[META_SCENE_SEED], scene.to_string());
        // The recorded duration is the episode's length at the platform's 100 Hz.
        assert!((a.duration_s - ep.len() as f64 / 100.0).abs() < 1e-12);
        assert!(
            ep.len() < platform.max_steps(),
            "succeeded before the limit"
        );
    }
    // Different goals per episode: the arms ended in different places.
    let last_arm = |ep: &Episode| ep.pairs[0].arm_q.as_ref().unwrap().row(ep.len() - 1)[0];
    assert!((last_arm(&driver.recordings[0]) - last_arm(&driver.recordings[1])).abs() > 1e-3);

    let s = Summary::new(&results);
    assert_eq!((s.episodes, s.successes, s.faults), (3, 3, 0));
    let mean = results.iter().map(|a| a.duration_s).sum::<f64>() / 3.0;
    assert!((s.mean_success_s.unwrap() - mean).abs() < 1e-12);
    assert!(
        s.line("collect")
            .starts_with("collect: 3/3 successful, 0 faults")
    );

    // Stop once two succeeded, out of at most five attempts.
    let mut driver = closing();
    let stop = StopRule {
        successes: Some(2),
        ..StopRule::attempts(5)
    };
    let results = run_copilot(
        &mut reach(5),
        &spec(stop),
        &[SkillId(0)],
        &CopilotConfig::default(),
        &mut driver,
    )
    .unwrap();
    assert_eq!(results.len(), 2);

    // A stop requested before the run records nothing.
    let flag = nestdex_core::StopFlag::new();
    flag.request();
    let stopped = RunSpec {
        stop_flag: Some(flag),
        ..spec(StopRule::attempts(3))
    };
    let mut driver = closing();
    let results = run_copilot(
        &mut reach(5),
        &stopped,
        &[SkillId(0)],
        &CopilotConfig::default(),
        &mut driver,
    )
    .unwrap();
    assert!(results.is_empty() && driver.recordings.is_empty());
}

#[test]
fn a_disconnect_ends_each_attempt_and_the_summary_names_it() {
    let faults = FaultSpec::parse("disconnect@step=30").unwrap();
    let mut platform = FaultyFactory::new(reach(5), faults, 1);
    let mut driver = closing();
    let results = run_copilot(
        &mut platform,
        &spec(StopRule::attempts(2)),
        &[SkillId(0)],
        &CopilotConfig::default(),
        &mut driver,
    )
    .unwrap();
    assert_eq!(results.len(), 2);
    for (a, ep) in results.iter().zip(&driver.recordings) {
        assert!(matches!(a.outcome, Outcome::Fault(_)), "{:?}", a.outcome);
        assert_eq!(ep.len(), 30, "saved complete up to the last full step");
    }
    let s = Summary::new(&results);
    assert_eq!((s.faults, s.successes, s.fault_reasons.len()), (2, 0, 2));
    assert!(
        s.line("collect").contains("episode 1 fault:"),
        "{}",
        s.line("x")
    );

    // --stop-on-fault: the first faulted attempt is the last.
    let stop = StopRule {
        on_fault: true,
        ..StopRule::attempts(4)
    };
    let mut platform =
        FaultyFactory::new(reach(5), FaultSpec::parse("disconnect@step=30").unwrap(), 1);
    let results = run_copilot(
        &mut platform,
        &spec(stop),
        &[SkillId(0)],
        &CopilotConfig::default(),
        &mut closing(),
    )
    .unwrap();
    assert_eq!(results.len(), 1);
}

/// Rollouts that replay a straight line to the goal of each episode's scene, handed the same
/// policy object back after each.
struct ToGoal {
    seed: u64,
    given: usize,
    returned: usize,
    recordings: usize,
}

impl RolloutDriver for ToGoal {
    type Policy = ReplayPolicy;

    fn policy(
        &mut self,
        e: usize,
        pairs: &[(usize, usize)],
    ) -> Result<(ReplayPolicy, EnsembleMode), BoxError> {
        assert_eq!(pairs, &[(7, 20)]);
        self.given += 1;
        // The same scene on a twin platform tells the goal.
        let mut twin = reach(self.seed);
        let _ = twin.robot_episode(e as u64)?;
        let hand = robots::hand().zero_posture();
        let row: Vec<f64> = twin
            .goal()
            .iter()
            .copied()
            .chain(hand.iter().map(|q| q + 0.3))
            .collect();
        let rows = vec![row; 400];
        Ok((ReplayPolicy::new(&rows, 1)?, EnsembleMode::FirstAction))
    }
    fn codec(&mut self, _k: usize, hand_dof: usize) -> Result<Box<dyn ActionCodec>, BoxError> {
        Ok(Box::new(IdentityCodec::new(hand_dof)))
    }
    fn give_back(&mut self, _policy: ReplayPolicy) {
        self.returned += 1;
    }
    fn episode(&mut self, _e: usize, rec: Option<Episode>, _a: &Attempt) -> Result<(), BoxError> {
        self.recordings += usize::from(rec.is_some());
        Ok(())
    }
}

#[test]
fn rollouts_judge_each_episode_and_hand_the_policy_back() {
    let mut platform = reach(9);
    let mut driver = ToGoal {
        seed: 9,
        given: 0,
        returned: 0,
        recordings: 0,
    };
    let results = run_rollouts(
        &mut platform,
        &spec(StopRule::attempts(3)),
        &AutonomousConfig::default(),
        &mut driver,
    )
    .unwrap();
    assert_eq!(results.len(), 3);
    assert!(results.iter().all(Attempt::success), "{results:?}");
    assert_eq!(
        (driver.given, driver.returned, driver.recordings),
        (3, 3, 3)
    );

    // Capped at 15 steps: too short to reach the goal and settle there for 20 steps, every
    // rollout fails at its cap.
    let capped = RunSpec {
        max_steps: Some(15),
        ..spec(StopRule::attempts(2))
    };
    let mut driver = ToGoal {
        seed: 9,
        given: 0,
        returned: 0,
        recordings: 0,
    };
    let results = run_rollouts(
        &mut reach(9),
        &capped,
        &AutonomousConfig::default(),
        &mut driver,
    )
    .unwrap();
    assert_eq!(results.len(), 2);
    assert!(results.iter().all(|a| !a.success()));
    assert!(
        results.iter().all(|a| (a.duration_s - 0.15).abs() < 1e-9),
        "{results:?}"
    );
}
