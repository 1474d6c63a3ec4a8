//! The simulator behind the hardware traits: stepping, read-outs, bad commands, faults.

use std::sync::{Arc, Mutex};

use nestdex_core::JointState;
use nestdex_hardware::{Camera, DexterousHand, Error as _, ErrorKind, FollowerArm, Frame};
use nestdex_sim::camera::CameraConfig;
use nestdex_sim::devices::{SimArm, SimCamera, SimFault, SimHand};
use nestdex_sim::objects::ObjectKind;
use nestdex_sim::scene::{GraspScene, closing_command};
use nestdex_sim::world::WorldConfig;

fn devices() -> (
    SimArm,
    SimHand,
    SimCamera,
    nestdex_sim::devices::SharedWorld,
) {
    let scene = GraspScene::new(ObjectKind::Bottle, 1, 0.0, 0.0);
    let world = Arc::new(Mutex::new(scene.world(WorldConfig::default(), 1)));
    (
        SimArm::new(world.clone(), 0),
        SimHand::new(world.clone(), 0),
        SimCamera::new(world.clone(), 0, CameraConfig::default()),
        world,
    )
}

#[test]
fn commanding_the_hand_advances_one_period_and_reads_follow() {
    let (mut arm, mut hand, mut cam, world) = devices();
    assert_eq!((arm.dof(), hand.dof(), cam.size()), (7, 20, (64, 64)));
    let mut a = JointState::zeros(7);
    arm.read_state(&mut a).unwrap();
    arm.command(&a.q.iter().map(|v| v.clamp(-2.8, 2.8)).collect::<Vec<_>>())
        .unwrap();
    assert_eq!(
        world.lock().unwrap().steps(),
        0,
        "the arm alone does not step"
    );
    let cmd = closing_command(0.5);
    for k in 0..150 {
        hand.command(&cmd).unwrap();
        assert_eq!(world.lock().unwrap().steps(), k + 1);
    }
    let mut h = JointState::zeros(20);
    hand.read_state(&mut h).unwrap();
    // The encoder reads near the command on free joints and the servo pushes where blocked.
    assert!(h.effort.iter().map(|e| e.abs()).sum::<f64>() > 0.5);
    assert!(h.q.iter().all(|v| v.is_finite()));
    let mut f = Frame {
        image: nestdex_core::RgbImage {
            width: 0,
            height: 0,
            rgb: vec![],
        },
        timestamp: 0.0,
    };
    cam.read_frame(&mut f).unwrap();
    assert_eq!(
        (f.image.width, f.image.height, f.image.rgb.len()),
        (64, 64, 64 * 64 * 3)
    );
    assert!((f.timestamp - 1.5).abs() < 1e-9);
}

#[test]
fn bad_commands_are_refused_and_faults_are_reported() {
    let (mut arm, mut hand, mut cam, world) = devices();
    let mut cmd = closing_command(0.5);
    cmd[3] = f64::NAN;
    let e = hand.command(&cmd).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidCommand);
    assert_eq!(
        world.lock().unwrap().steps(),
        0,
        "nothing non-finite reaches the hand"
    );
    let e = arm.command(&[9.0; 7]).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::LimitViolation);
    assert!(e.to_string().contains("joint 0"), "{e}");
    assert!(hand.command(&[0.0; 3]).is_err());
    cam.set_fault(SimFault {
        after: Some(0),
        kind: Some(ErrorKind::Disconnected),
    });
    let mut f = Frame {
        image: nestdex_core::RgbImage {
            width: 0,
            height: 0,
            rgb: vec![],
        },
        timestamp: 0.0,
    };
    let e = cam.read_frame(&mut f).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Disconnected);
    assert!(e.to_string().contains("camera"), "{e}");
}
