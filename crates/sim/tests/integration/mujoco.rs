//! The simulator's tasks on MuJoCo physics (feature `mujoco`), against the embedded physics.

use nestdex_copilot::Platform;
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
