//! `nestdex-mujoco`'s scenes and devices against the embedded simulator where both model the
//! same thing (feature `mujoco`).

use nestdex_core::JointState;
use nestdex_hardware::{Camera, DexterousHand, FollowerArm, Frame};
use nestdex_kinematics::robots;
use nestdex_mujoco::devices::{CameraSpec, MjArm, MjCamera, MjHand, share};
use nestdex_mujoco::engine::MjWorld;
use nestdex_sim::camera::CameraConfig;
use nestdex_sim::hand::{HandParams, HandState};
use nestdex_sim::mujoco::{camera_spec, scene_spec};
use nestdex_sim::objects::ObjectKind;
use nestdex_sim::scene::{GraspScene, closing_command};
use nestdex_sim::world::{World, WorldConfig};

fn bottle_world(seed: u64) -> (GraspScene, World) {
    let scene = GraspScene::new(ObjectKind::Bottle, seed, 0.0, 0.0);
    let world = scene.world(WorldConfig::default(), seed);
    (scene, world)
}

fn mujoco(world: &World, substeps: usize) -> MjWorld {
    let (arm, hand) = (robots::arm(), robots::hand());
    let capsules = robots::hand_capsules(&hand);
    MjWorld::new(&scene_spec(world), &arm, &hand, &capsules, substeps).unwrap()
}

#[test]
fn the_scene_compiles_with_every_joint_and_actuator() {
    let (_, world) = bottle_world(7);
    let mj = mujoco(&world, 20);
    let m = mj.model();
    // 7 arm joints, 20 finger links and 20 motors, one free joint (7 coordinates).
    assert_eq!(m.nq(), 7 + 40 + 7);
    assert_eq!(m.nu(), 7 + 20);
    assert_eq!(m.ntendon(), 20);
    // The initial state is the simulator's: the arm joints and the open hand.
    let mut q = vec![0.0; 7];
    mj.arm_positions(0, &mut q);
    assert_eq!(q, world.pairs()[0].arm_q);
    // The palm is where the simulator's forward kinematics puts it (to 1e-9 m).
    let (a, b) = (mj.palm(0), world.pairs()[0].palm());
    assert!((a.pos - b.pos).norm() < 1e-9, "{:?} vs {:?}", a.pos, b.pos);
    assert!((a.rot - b.rot).abs().max() < 1e-9);
}

/// Index MCP commanded from 0 to 1 rad in free space, read at 2 kHz: (time to 50 %, peak,
/// value after 0.5 s) of the motor angle θ.
fn step_response(read: &mut dyn FnMut(f64) -> f64) -> (f64, f64, f64) {
    let dt = 5e-4;
    let (mut t50, mut peak, mut last) = (f64::NAN, f64::MIN, 0.0);
    for i in 1..=1000 {
        let v = read(1.0);
        let t = i as f64 * dt;
        if t50.is_nan() && v >= 0.5 {
            t50 = t;
        }
        peak = peak.max(v);
        last = v;
    }
    (t50, peak, last)
}

#[test]
fn one_finger_steps_as_on_the_embedded_hand() {
    // MuJoCo: the scene without objects, one physics step per read.
    let (_, mut world) = bottle_world(7);
    let mut spec = scene_spec(&world);
    spec.objects.clear();
    let (arm, hand) = (robots::arm(), robots::hand());
    let capsules = robots::hand_capsules(&hand);
    let index_mcp = 4;
    let respond = |spec: &nestdex_mujoco::scene::SceneSpec| {
        let mut mj = MjWorld::new(spec, &arm, &hand, &capsules, 1).unwrap();
        let mut cmd = vec![0.0; 20];
        mj.hand_link_positions(0, &mut cmd);
        let mut out = vec![0.0; 20];
        step_response(&mut |target| {
            cmd[index_mcp] = target;
            mj.command_hand(0, &cmd).unwrap();
            mj.step().unwrap();
            mj.hand_motor_positions(0, &mut out);
            out[index_mcp]
        })
    };
    let mujoco = respond(&spec);
    // With the URDF's finger masses the joint carries the distal links too: slower.
    spec.hand.urdf_link_inertia = true;
    let urdf = respond(&spec);
    // The embedded simulator's hand model, same parameters, same rate.
    let params = HandParams::default();
    let h = robots::hand();
    let mut state = HandState::new(
        &world.pair_mut(0).hand.link.clone(),
        &h.lower_limits(),
        &h.upper_limits(),
    );
    let sim = step_response(&mut |target| {
        state.command[index_mcp] = target;
        state.substep(&params, &[0.0; 20], 5e-4);
        state.motor[index_mcp]
    });
    eprintln!(
        "step response (t50 s, peak rad, after 0.5 s): MuJoCo {mujoco:?}, with URDF link inertia {urdf:?}, nestdex-sim {sim:?}"
    );
    assert!(urdf.0 > mujoco.0, "{urdf:?} vs {mujoco:?}");
    // Both settle on the command; their rise times agree to 2 ms and their peaks to 0.05 rad.
    assert!((mujoco.2 - 1.0).abs() < 0.01 && (sim.2 - 1.0).abs() < 0.01);
    assert!((mujoco.0 - sim.0).abs() <= 2e-3, "{mujoco:?} vs {sim:?}");
    assert!((mujoco.1 - sim.1).abs() <= 0.05, "{mujoco:?} vs {sim:?}");
}

/// Closes the hand on the bottle (the fingers over 0.8 s, then the thumb over 0.6 s) while the
/// arm holds still; returns the bottle's pose at every 10 ms step and the hand's last reading.
fn close_on_the_bottle(seed: u64, steps: usize) -> (Vec<[f64; 12]>, JointState) {
    let (_, world) = bottle_world(seed);
    let shared = share(mujoco(&world, 20));
    let mut arm = MjArm::new(shared.clone(), 0, robots::arm().limits());
    let mut hand = MjHand::new(shared.clone(), 0, robots::hand().limits());
    let close = closing_command(0.5);
    let open = world.pairs()[0].hand.link.clone();
    let hold = world.pairs()[0].arm_q.clone();
    let mut poses = Vec::new();
    for step in 0..steps {
        let t = step as f64 * 0.01;
        let fingers = (t / 0.8).min(1.0);
        let thumb = ((t - 0.6) / 0.6).clamp(0.0, 1.0);
        let cmd: Vec<f64> = (0..open.len())
            .map(|j| {
                let c = if j < 4 { thumb } else { fingers };
                open[j] + (close[j] - open[j]) * c
            })
            .collect();
        arm.command(&hold).unwrap();
        hand.command(&cmd).unwrap();
        let w = shared.lock().unwrap();
        let p = w.world.object_pose(0);
        let mut row = [0.0; 12];
        row[..3].copy_from_slice(p.pos.as_slice());
        row[3..].copy_from_slice(p.rot.as_slice());
        poses.push(row);
    }
    let mut state = JointState::zeros(20);
    hand.read_state(&mut state).unwrap();
    (poses, state)
}

#[test]
fn a_bottle_left_alone_rests_on_the_table() {
    // The open hand around it, never commanded to close: the bottle stands where it was put and
    // the table carries its weight.
    let (scene, world) = bottle_world(7);
    let mut mj = mujoco(&world, 20);
    let open = world.pairs()[0].hand.link.clone();
    for _ in 0..200 {
        mj.command_hand(0, &open).unwrap();
        mj.step().unwrap();
    }
    let p = mj.object_pose(0);
    assert!((p.pos - scene.pose.pos).norm() < 1e-3, "{:?}", p.pos);
    assert!(p.rot[(2, 2)] > 0.9999, "tilted: {}", p.rot[(2, 2)]);
    assert_eq!(mj.hand_object_contacts(0, 0).0, 0);
    // The bottle's mass is the simulator's.
    let body = mj
        .model()
        .name_to_id(
            nestdex_mujoco::engine::mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY,
            "object_bottle0",
        )
        .unwrap();
    assert!((mj.model().body_mass()[body] - scene.spec.mass).abs() < 1e-12);
}

#[test]
fn closing_on_the_bottle_touches_it_and_the_efforts_rise() {
    let (poses, state) = close_on_the_bottle(7, 60);
    // The fingers met the bottle: it moved off its resting place.
    let (first, last) = (poses[0], poses[poses.len() - 1]);
    let moved = ((last[0] - first[0]).powi(2) + (last[1] - first[1]).powi(2)).sqrt();
    assert!(moved > 1e-3, "{moved}");
    // A finger pressing on it reads past its link and pushes: some servo works against the
    // contact while the free joints have settled on their commands.
    let peak = state.effort.iter().map(|e| e.abs()).fold(0.0, f64::max);
    assert!(peak > 0.01, "{:?}", state.effort);
}

#[test]
fn the_same_seed_gives_the_same_episode() {
    // Bit for bit: the bottle's pose at every step (its contacts with the closing hand included)
    // and the hand's last reading.
    let a = close_on_the_bottle(7, 150);
    let b = close_on_the_bottle(7, 150);
    assert!(a.0 == b.0, "the bottle's trajectories differ");
    assert_eq!(a.1, b.1);
}

#[test]
fn the_wrist_camera_sees_what_the_embedded_camera_sees() {
    let (_, world) = bottle_world(7);
    let config = CameraConfig::default();
    let mut sim_rgb = Vec::new();
    nestdex_sim::camera::render(&world, 0, &config, &mut sim_rgb);
    let shared = share(mujoco(&world, 20));
    let mut camera = MjCamera::new(shared, 0, camera_spec(&config));
    let mut frame = Frame::black(config.width, config.height);
    camera.read_frame(&mut frame).unwrap();
    assert_eq!(frame.image.rgb.len(), sim_rgb.len());
    let diff: Vec<f64> = frame
        .image
        .rgb
        .iter()
        .zip(&sim_rgb)
        .map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs())
        .collect();
    let mean = diff.iter().sum::<f64>() / diff.len() as f64;
    let differing = diff
        .chunks(3)
        .filter(|p| p.iter().any(|d| *d > 8.0))
        .count();
    eprintln!(
        "camera: mean |MuJoCo − sim| {mean:.2} levels, {differing} of {} pixels differ by > 8",
        config.width * config.height
    );
    // The bottle fills part of the view on both.
    let blue = |rgb: &[u8]| rgb.chunks(3).filter(|p| p[2] > p[0] + 60).count();
    assert!(blue(&frame.image.rgb) > 200, "{}", blue(&frame.image.rgb));
    assert!(mean < 6.0, "{mean}");
}

#[test]
fn a_scene_camera_from_above_sees_the_bottle_top_at_its_centre() {
    use nalgebra::{Matrix3, Vector3};
    use nestdex_mujoco::scene::Placement;
    let (scene, world) = bottle_world(7);
    let mut mj = mujoco(&world, 20);
    let b = scene.pose.pos;
    // 0.3 m above the bottle's top, looking straight down.
    let cam = Placement {
        rot: Matrix3::from_columns(&[Vector3::x(), -Vector3::y(), -Vector3::z()]),
        pos: Vector3::new(b.x, b.y, 0.5),
    };
    let spec = CameraSpec {
        width: 33,
        height: 33,
        fov_deg: 40.0,
        pose_in_palm: Placement::identity(),
    };
    let mut rgb = Vec::new();
    mj.render_from(&cam, &spec, false, &mut rgb);
    let px = |r: usize, c: usize| &rgb[(r * 33 + c) * 3..(r * 33 + c) * 3 + 3];
    // The bottle's top faces the camera: its colour, lit at the shading's full normal factor.
    let (centre, corner) = (px(16, 16), px(0, 0));
    let expect = [70.0, 130.0, 220.0].map(|c: f64| {
        let light = Vector3::new(0.3, 0.25, 1.0).normalize();
        (c * (0.35 + 0.65 * light.z)).round() as u8
    });
    assert_eq!(centre, expect);
    // A corner of the view is the table (1.3 m wide at this distance, no bottle).
    assert!(corner[0] > corner[2], "{corner:?}");
}

#[test]
fn the_devices_refuse_what_the_simulators_devices_refuse_and_change_nothing() {
    use nestdex_hardware::{Error as _, ErrorKind};
    let (_, world) = bottle_world(7);
    let shared = share(mujoco(&world, 20));
    let limits = robots::arm().limits();
    let mut arm = MjArm::new(shared.clone(), 0, limits.clone());
    let mut hand = MjHand::new(shared.clone(), 0, robots::hand().limits());
    let mut q = world.pairs()[0].arm_q.clone();
    q[3] = limits[3].1 + 0.1;
    assert_eq!(
        arm.command(&q).unwrap_err().kind(),
        ErrorKind::LimitViolation
    );
    q[3] = f64::NAN;
    assert_eq!(
        arm.command(&q).unwrap_err().kind(),
        ErrorKind::InvalidCommand
    );
    assert_eq!(
        hand.command(&[0.0; 3]).unwrap_err().kind(),
        ErrorKind::InvalidCommand
    );
    // Nothing reached MuJoCo and no period ran.
    let w = shared.lock().unwrap();
    assert_eq!(w.world.steps(), 0);
    let arm_ctrl: Vec<f64> = w.world.data().ctrl()[..7].to_vec();
    assert_eq!(arm_ctrl, world.pairs()[0].arm_q);
    drop(w);
    // The library call refuses a wrong length too.
    let mut mj = mujoco(&world, 20);
    assert!(matches!(
        mj.command_hand(0, &[0.0; 19]),
        Err(nestdex_mujoco::Error::Command(_))
    ));
}

#[test]
fn the_link_forces_sum_to_the_hands_contact_force_and_reach_the_mirrored_fingers() {
    use nestdex_sim::mujoco::MujocoDemo;
    use nestdex_sim::scene::GraspTechnique;
    let scene =
        GraspScene::with_technique(ObjectKind::Bottle, 3, 0.0, 0.0, GraspTechnique::ThumbPost);
    let world = scene.world(WorldConfig::default(), 3);
    let mut mj = MujocoDemo::new(world).unwrap();
    let arm = mj.world().pairs()[0].arm_q.clone();
    let mut hand = GraspTechnique::ThumbPost.open_hand(&scene.spec);
    let links = robots::hand().link_count();
    let mut touched = 0;
    let close = closing_command(0.6);
    for step in 0..80 {
        let f = (step as f64 / 60.0).min(1.0);
        for (h, c) in hand.iter_mut().zip(&close).skip(4) {
            *h = c * f;
        }
        mj.step_with(&arm, &hand).unwrap();
        let mut per_link = vec![0.0; links];
        mj.mujoco().hand_link_forces(0, 0, &mut per_link);
        let (_, total) = mj.mujoco().hand_object_contacts(0, 0);
        assert!((per_link.iter().sum::<f64>() - total).abs() < 1e-9 * total.max(1.0));
        let fingers: f64 = (0..5).map(|f| mj.world().finger_force(0, f)).sum();
        assert!(
            (fingers - total).abs() < 1e-9 * total.max(1.0),
            "{fingers} vs {total}"
        );
        touched += usize::from(total > 0.5);
    }
    assert!(
        touched > 10,
        "the closing fingers pressed on the bottle ({touched} steps)"
    );
}

#[test]
fn the_mujoco_grasp_bench_places_each_object_and_reads_mujocos_contact_force() {
    use nestdex_hardware::DexterousHand;
    use nestdex_hardware::bench::{GraspBench, Placement};
    use nestdex_sim::mujoco::MujocoGraspBench;
    let mut bench = MujocoGraspBench;
    assert_eq!(bench.objects(), ["scallion", "bottle", "radish", "cup"]);
    assert!(bench.place("teapot", &Placement::nominal(7)).is_err());
    let mut hand = bench.place("bottle", &Placement::nominal(7)).unwrap();
    // Open (the thumb at the post): no contact.
    assert_eq!(bench.normal_force(&hand), 0.0);
    let open = nestdex_sim::scene::GraspTechnique::ThumbPost.open_hand(&ObjectKind::Bottle.spec());
    let close = closing_command(0.6);
    let mut peak: f64 = 0.0;
    for step in 0..100 {
        let f = (step as f64 / 60.0).min(1.0);
        let cmd: Vec<f64> = open
            .iter()
            .zip(&close)
            .enumerate()
            .map(|(j, (o, c))| if j < 4 { *o } else { o + f * (c - o) })
            .collect();
        hand.command(&cmd).unwrap();
        peak = peak.max(bench.normal_force(&hand));
    }
    assert!(peak > 1.0, "{peak}");
}
