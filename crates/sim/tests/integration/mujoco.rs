//! The simulator's tasks on MuJoCo physics (feature `mujoco`), against the embedded physics.

use nestdex_copilot::Platform;
use nestdex_copilot::TaskJudge;
use nestdex_hardware::DeviceFactory;
use nestdex_hardware::{Clutch, DexterousHand, FollowerArm, LeaderArm};
use nestdex_sim::mujoco::MujocoPlatform;
use nestdex_sim::platform::SimPlatform;
use nestdex_sim::scene::closing_command;

/// Plays episode `episode` of `platform` with the scripted operator's leader and clutch and a
/// hand that closes with the clutch (`closing_command(c)`) until the judge decides: the
/// verdict, the step it came at and the largest lift of the first object.
fn play<P: Platform>(platform: &mut P, episode: u64) -> (Option<bool>, usize) {
    let mut pairs = platform.operator_episode(episode).ok().unwrap();
    let mut q = vec![0.0; 7];
    for step in 0..platform.max_steps() {
        for d in pairs.iter_mut() {
            d.leader.read_positions(&mut q).ok().unwrap();
            let c = d.clutch.read().ok().unwrap().0;
            d.arm.command(&q).ok().unwrap();
            d.hand
                .command(&closing_command(c.clamp(0.0, 1.0)))
                .ok()
                .unwrap();
        }
        let arms: Vec<&P::Arm> = pairs.iter().map(|d| &d.arm).collect();
        let hands: Vec<&P::Hand> = pairs.iter().map(|d| &d.hand).collect();
        if let Some(v) = platform.judge(step, &arms, &hands) {
            return (Some(v), step);
        }
    }
    (None, platform.max_steps())
}

#[test]
fn the_same_episode_plays_on_both_engines_and_the_judge_reads_mujocos_state() {
    let mut sim = SimPlatform::named("bottle-grasp", 3).unwrap();
    let mut mj = MujocoPlatform::named("bottle-grasp", 3).unwrap();
    assert_eq!(mj.description().name, "mujoco-bottle-grasp");
    assert_eq!(mj.scene_seed(0), sim.scene_seed(0));
    let (sim_verdict, sim_step) = play(&mut sim, 0);
    let (mj_verdict, mj_step) = play(&mut mj, 0);
    let d_sim = sim.sim_diagnosis(sim_verdict == Some(true)).unwrap();
    let d_mj = mj.sim().sim_diagnosis(mj_verdict == Some(true)).unwrap();
    eprintln!(
        "bottle grasp, scene 0, hand closing with the clutch: nestdex-sim {sim_verdict:?} at step {sim_step} ({d_sim:?}); MuJoCo {mj_verdict:?} at step {mj_step} ({d_mj:?})"
    );
    // The embedded engine grasps and holds (the copilot's scripted-hand check).
    assert_eq!(sim_verdict, Some(true));
    // On MuJoCo the verdict comes from MuJoCo's state: the episode ends with a verdict, and
    // the diagnosis measured there (peak force from MuJoCo's contacts) is not the embedded one.
    assert!(mj_verdict.is_some());
    assert!(
        d_mj.peak_force_n > 0.0,
        "the hand touched the bottle on MuJoCo"
    );
    assert_ne!(d_mj.peak_force_n, d_sim.peak_force_n);
}

/// Records demo `index` of `config` on MuJoCo, then raises the palm 10 cm over 1 s (joint
/// space, minimum jerk) with the demo's last hand command and holds it 1.5 s: the demo and the
/// number of 10 ms steps the object's centre was at least 5 cm above where it stood.
fn demo_then_lift(
    config: &nestdex_sim::demos::SkillDemoConfig,
    index: usize,
) -> (nestdex_sim::demos::SkillDemo, usize, f64) {
    use nestdex_sim::mujoco::mujoco_skill_demo;
    use nestdex_sim::scene::{arm_base, arm_for, palm_ik};
    let (demo, mut physics) = mujoco_skill_demo(config, index).unwrap();
    let pair = &physics.world().pairs()[0];
    let (q0, mut up) = (pair.arm_q.clone(), *pair.palm());
    up.pos.z += 0.10;
    let q1 = arm_for(&mut palm_ik(), &arm_base(0), &up, &q0).q;
    let hand = *demo.commands.last().unwrap();
    let rest = physics.world().objects()[0].spec.rest_height();
    let mut above = 0;
    for s in 0..250 {
        let a = ((s + 1) as f64 / 100.0).min(1.0);
        let a = a * a * a * (10.0 - 15.0 * a + 6.0 * a * a);
        let q: Vec<f64> = q0.iter().zip(&q1).map(|(x, y)| x + a * (y - x)).collect();
        physics.step_with(&q, &hand).unwrap();
        if physics.mujoco().object_pose(0).pos.z - rest >= 0.05 {
            above += 1;
        }
    }
    let tilt = physics.mujoco().object_pose(0).rot[(2, 2)]
        .acos()
        .to_degrees();
    (demo, above, tilt)
}

#[test]
fn skill_demos_on_mujoco_lift_upright_objects_with_the_thumb_post_and_not_with_the_wrap() {
    use nestdex_sim::demos::SkillDemoConfig;
    use nestdex_sim::human::HumanSkill;
    use nestdex_sim::objects::ObjectKind;
    use nestdex_sim::scene::GraspTechnique;
    let mut config =
        SkillDemoConfig::new(HumanSkill::Grasp, vec![ObjectKind::Bottle, ObjectKind::Cup]);
    for technique in GraspTechnique::ALL {
        config.technique = technique;
        let mut lifted = 0;
        for index in 0..4 {
            let (demo, above, tilt) = demo_then_lift(&config, index);
            eprintln!(
                "{} demo {index} ({}): final hand force {:.1} N, {above} steps ≥ 5 cm up, tilt {tilt:.1}°",
                technique.name(),
                demo.object.name(),
                demo.final_normal_force
            );
            // The thumb is held at the post, never retargeted, on these upright objects.
            if technique == GraspTechnique::ThumbPost {
                assert!(
                    demo.commands
                        .iter()
                        .all(|c| c[..4] == nestdex_sim::scene::THUMB_POST)
                );
            }
            // At least 1 s (100 steps) with the object ≥ 5 cm up counts as lifted.
            if above >= 100 {
                lifted += 1;
            }
        }
        match technique {
            // Measured: 4 of 4 held 1.9 s above 5 cm.
            GraspTechnique::ThumbPost => assert_eq!(lifted, 4),
            // Measured: the fingers push the free bottle over before the thumb opposes them.
            GraspTechnique::Wrap => assert_eq!(lifted, 0),
        }
    }
}

/// Plays episodes `0..n` of `platform` with the scripted operator's leader and clutch and a
/// hand that replays `positions` the way the copilot steps a skill: the index moves one step
/// per control period towards clutch · (length − 1). The verdicts and diagnoses.
fn replay_skill(
    platform: &mut MujocoPlatform,
    positions: &[[f64; 20]],
    n: u64,
) -> Vec<(Option<bool>, nestdex_sim::tasks::Diagnosis)> {
    let mut out = Vec::new();
    for episode in 0..n {
        let mut pairs = platform.operator_episode(episode).ok().unwrap();
        let (mut q, mut index, mut verdict) = (vec![0.0; 7], 0usize, None);
        for step in 0..platform.max_steps() {
            let d = &mut pairs[0];
            d.leader.read_positions(&mut q).ok().unwrap();
            let c = d.clutch.read().ok().unwrap().0.clamp(0.0, 1.0);
            d.arm.command(&q).ok().unwrap();
            let target = (c * (positions.len() - 1) as f64).round() as usize;
            index = match target.cmp(&index) {
                std::cmp::Ordering::Greater => index + 1,
                std::cmp::Ordering::Less => index - 1,
                std::cmp::Ordering::Equal => index,
            };
            d.hand.command(&positions[index]).ok().unwrap();
            let arms: Vec<_> = pairs.iter().map(|d| &d.arm).collect();
            let hands: Vec<_> = pairs.iter().map(|d| &d.hand).collect();
            if let Some(v) = platform.judge(step, &arms, &hands) {
                verdict = Some(v);
                break;
            }
        }
        let d = platform.sim().sim_diagnosis(verdict == Some(true)).unwrap();
        out.push((verdict, d));
    }
    out
}

#[test]
fn a_mujoco_grasp_demo_replayed_through_the_clutch_lifts_and_holds_the_bottle_on_mujoco() {
    use nestdex_mujoco::scene::Contacts;
    use nestdex_sim::demo_set::DemoEngine;
    use nestdex_sim::demos::SkillDemoConfig;
    use nestdex_sim::human::HumanSkill;
    use nestdex_sim::mujoco::mujoco_skill_demo;
    use nestdex_sim::objects::ObjectKind;
    use nestdex_sim::tasks::FailureMode;
    let mut config = SkillDemoConfig::new(HumanSkill::Grasp, vec![ObjectKind::Bottle]);
    config.technique = DemoEngine::Mujoco.technique();
    config.squeeze = DemoEngine::Mujoco.squeeze();
    // What the inner policy learns: the demonstration's recorded hand positions.
    let demo = mujoco_skill_demo(&config, 2).unwrap().0;
    let mut mj = MujocoPlatform::named("bottle-grasp", 0).unwrap();
    let runs = replay_skill(&mut mj, &demo.q, 3);
    let mut soft = MujocoPlatform::named("bottle-grasp", 0)
        .unwrap()
        .with_contacts(Contacts::default());
    let soft_runs = replay_skill(&mut soft, &demo.q, 3);
    for (name, r) in [
        ("elliptic, impratio 10", &runs),
        ("MuJoCo's defaults", &soft_runs),
    ] {
        for (v, d) in r.iter() {
            eprintln!(
                "{name}: {v:?}, {:?}, first hold {:?} s, lift {:.3} m, {:.2} s ≥ 5 cm up, peak {:.1} N",
                d.failure, d.first_hold_s, d.max_lift_m, d.up_5cm_s, d.peak_force_n
            );
        }
    }
    // The same seed gives the same episode: a second platform replays episode 0 to the same
    // verdict and the same measures, bit for bit (first hold, lift, peak force, time up).
    let again = replay_skill(
        &mut MujocoPlatform::named("bottle-grasp", 0).unwrap(),
        &demo.q,
        1,
    );
    assert_eq!(again[0], runs[0]);
    // The task's own judge on MuJoCo's state: held 5.5 s after closure, lifted, no slip.
    for (v, d) in &runs {
        assert_eq!(*v, Some(true), "{d:?}");
        assert!(d.up_5cm_s >= 1.0 && d.max_lift_m >= 0.05, "{d:?}");
    }
    // With MuJoCo's default (pyramidal, impratio 1) friction the bottle creeps 5 mm through
    // the same grasp: measured, every attempt fails on slip.
    assert!(
        soft_runs
            .iter()
            .all(|(v, d)| *v == Some(false) && d.failure == Some(FailureMode::Slipped)),
        "{soft_runs:?}"
    );
}

#[test]
fn on_mujoco_the_demonstrators_bottle_squeeze_of_0_10_lets_it_slip_and_0_20_holds_it() {
    use nestdex_sim::demo_set::DemoEngine;
    use nestdex_sim::demos::SkillDemoConfig;
    use nestdex_sim::human::HumanSkill;
    use nestdex_sim::mujoco::mujoco_skill_demo;
    use nestdex_sim::objects::ObjectKind;
    let mut config = SkillDemoConfig::new(HumanSkill::Grasp, vec![ObjectKind::Bottle]);
    config.technique = DemoEngine::Mujoco.technique();
    let mut held = Vec::new();
    for squeeze in [0.10, 0.20] {
        config.squeeze.bottle = squeeze;
        let mut ok = 0;
        for index in [2, 3] {
            let demo = mujoco_skill_demo(&config, index).unwrap().0;
            let mut mj = MujocoPlatform::named("bottle-grasp", 0).unwrap();
            for (v, d) in replay_skill(&mut mj, &demo.q, 2) {
                eprintln!(
                    "squeeze {squeeze}, demo {index}: {v:?} {:?}, {:.2} s ≥ 5 cm up, peak {:.1} N",
                    d.failure, d.up_5cm_s, d.peak_force_n
                );
                ok += usize::from(v == Some(true));
            }
        }
        held.push(ok);
    }
    // Measured: 0 of 4 at 0.10 (each slipped 5 mm), 4 of 4 at 0.20.
    assert_eq!(held, [0, 4]);
    assert_eq!(DemoEngine::Mujoco.squeeze().bottle, 0.20);
}
