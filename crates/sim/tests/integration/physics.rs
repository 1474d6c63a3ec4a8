//! The simulator's quality bars: contact stops the fingers at object-dependent postures with
//! rising effort, an over-strong command crushes the cup, a too-weak one lets the bottle slip,
//! a good one holds it; determinism; the camera sees the scene.

use nestdex_sim::camera::{CameraConfig, render};
use nestdex_sim::objects::ObjectKind;
use nestdex_sim::scene::{GraspScene, arm_base, arm_for, closing_command, open_hand, palm_ik};
use nestdex_sim::world::{World, WorldConfig};

/// Ramps the hand from open to `closing_command(fraction)` over 1 s, holds 1 s.
fn close(world: &mut World, fraction: f64) {
    let open = open_hand();
    let cmd = closing_command(fraction);
    for step in 0..200 {
        let s = (step as f64 / 100.0).min(1.0);
        let c: Vec<f64> = open
            .iter()
            .zip(&cmd)
            .map(|(o, c)| o + s * (c - o))
            .collect();
        world.pair_mut(0).hand.command.copy_from_slice(&c);
        world.step();
    }
}

/// Lifts the palm by `dz` (IK) and runs `steps` steps.
fn lift(world: &mut World, dz: f64, steps: usize) {
    let mut ik = palm_ik();
    let mut up = *world.pairs()[0].palm();
    up.pos.z += dz;
    let seed = world.pairs()[0].arm_q.clone();
    let sol = arm_for(&mut ik, &arm_base(0), &up, &seed);
    assert!(sol.position_error < 1e-3, "{sol:?}");
    world.pair_mut(0).arm_command.copy_from_slice(&sol.q);
    for _ in 0..steps {
        world.step();
    }
}

fn mean_flexion(world: &World) -> f64 {
    let q = &world.pairs()[0].hand.link;
    let flex: Vec<f64> = (4..20).filter(|j| j % 4 != 1).map(|j| q[j]).collect();
    flex.iter().sum::<f64>() / flex.len() as f64
}

#[test]
fn closing_stops_at_object_dependent_postures_with_rising_effort() {
    // Free air: the fingers reach the command.
    let scene = GraspScene::new(ObjectKind::Bottle, 1, 0.0, 0.0);
    let mut free = World::new(
        WorldConfig::default(),
        vec![nestdex_sim::world::PairInit {
            base: arm_base(0),
            arm_q: scene.arm_q.clone(),
            hand_q: open_hand(),
        }],
        vec![],
        vec![],
        1,
    );
    close(&mut free, 0.5);
    let free_flex = mean_flexion(&free);
    let free_effort: f64 = free.pairs()[0]
        .hand
        .servo_torque
        .iter()
        .map(|t| t.abs())
        .sum();
    let mut finals = Vec::new();
    for kind in ObjectKind::ALL {
        let scene = GraspScene::new(kind, 1, 0.0, 0.0);
        let mut w = scene.world(WorldConfig::default(), 1);
        close(&mut w, 0.5);
        let flex = mean_flexion(&w);
        let effort: f64 = w.pairs()[0].hand.servo_torque.iter().map(|t| t.abs()).sum();
        assert!(
            flex < free_flex - 0.05,
            "{}: flexion {flex} vs free {free_flex}",
            kind.name()
        );
        assert!(
            effort > 5.0 * free_effort.max(0.01),
            "{}: effort {effort} vs free {free_effort}",
            kind.name()
        );
        assert!(w.objects()[0].normal_force > 1.0, "{}", kind.name());
        finals.push((kind, w.pairs()[0].hand.link.clone()));
    }
    // Distinct postures per object.
    for i in 0..finals.len() {
        for j in i + 1..finals.len() {
            let d: f64 = finals[i]
                .1
                .iter()
                .zip(&finals[j].1)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(
                d > 0.1,
                "{} vs {}: {d}",
                finals[i].0.name(),
                finals[j].0.name()
            );
        }
    }
}

#[test]
fn effort_rises_as_the_fingers_meet_the_bottle() {
    let scene = GraspScene::new(ObjectKind::Bottle, 2, 0.0, 0.0);
    let mut w = scene.world(WorldConfig::default(), 2);
    let open = open_hand();
    let cmd = closing_command(0.6);
    let mut effort = Vec::new();
    for step in 0..200 {
        let s = (step as f64 / 100.0).min(1.0);
        let c: Vec<f64> = open
            .iter()
            .zip(&cmd)
            .map(|(o, c)| o + s * (c - o))
            .collect();
        w.pair_mut(0).hand.command.copy_from_slice(&c);
        w.step();
        effort.push(
            w.pairs()[0]
                .hand
                .servo_torque
                .iter()
                .map(|t| t.abs())
                .sum::<f64>(),
        );
    }
    // Early in the closure (free motion) the effort is small; at the end (blocked) it is large.
    let early = effort[10..20].iter().sum::<f64>() / 10.0;
    let late = effort[180..200].iter().sum::<f64>() / 20.0;
    assert!(late > 4.0 * early, "early {early}, late {late}");
}

#[test]
fn an_over_strong_command_crushes_the_cup_and_a_gentle_one_lifts_it() {
    let scene = GraspScene::new(ObjectKind::Cup, 3, 0.0, 0.0);
    let mut strong = scene.world(WorldConfig::default(), 3);
    close(&mut strong, 0.9);
    assert!(
        strong.objects()[0].crushed,
        "peak {}",
        strong.objects()[0].peak_force
    );
    let mut gentle = scene.world(WorldConfig::default(), 3);
    close(&mut gentle, 0.3);
    assert!(
        !gentle.objects()[0].crushed,
        "peak {}",
        gentle.objects()[0].peak_force
    );
    lift(&mut gentle, 0.08, 300);
    let cup = &gentle.objects()[0];
    assert!(cup.is_held() && cup.lift() > 0.07, "lift {}", cup.lift());
}

#[test]
fn a_too_weak_command_lets_the_bottle_slip_and_a_firm_one_holds_it_for_5_5_s() {
    let scene = GraspScene::new(ObjectKind::Bottle, 4, 0.0, 0.0);
    let mut weak = scene.world(WorldConfig::default(), 4);
    close(&mut weak, 0.2);
    lift(&mut weak, 0.08, 300);
    let b = &weak.objects()[0];
    assert!(
        !b.is_held() || b.slip > 0.005 || b.lift() < 0.06,
        "lift {} slip {}",
        b.lift(),
        b.slip
    );
    let mut firm = scene.world(WorldConfig::default(), 4);
    close(&mut firm, 0.5);
    lift(&mut firm, 0.08, 650);
    let b = &firm.objects()[0];
    assert!(b.is_held() && b.lift() > 0.07, "lift {}", b.lift());
    assert!(b.slip < 1e-3 && !b.dropped && !b.crushed, "slip {}", b.slip);
}

#[test]
fn the_same_seed_gives_the_same_episode_bit_for_bit() {
    let run = |seed: u64| {
        let scene = GraspScene::new(ObjectKind::Radish, seed, 0.01, 0.05);
        let mut w = scene.world(WorldConfig::default(), seed);
        close(&mut w, 0.5);
        let (mut q, mut e) = (vec![0.0; 20], vec![0.0; 20]);
        w.read_hand(0, &mut q, &mut e);
        let bits: Vec<u64> = q.iter().chain(&e).map(|v| v.to_bits()).collect();
        (bits, w.objects()[0].pose.pos.x.to_bits())
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

fn object_pixels(rgb: &[u8], colour: [u8; 3]) -> Vec<(usize, usize)> {
    rgb.chunks_exact(3)
        .enumerate()
        .filter(|(_, px)| {
            // Shaded object colour: proportional to the base colour (hue test).
            let (r, g, b) = (f64::from(px[0]), f64::from(px[1]), f64::from(px[2]));
            let (cr, cg, cb) = (
                f64::from(colour[0]),
                f64::from(colour[1]),
                f64::from(colour[2]),
            );
            let k = (r + g + b) / (cr + cg + cb);
            (r - k * cr).abs() < 12.0 && (g - k * cg).abs() < 12.0 && (b - k * cb).abs() < 12.0
        })
        .map(|(i, _)| (i % 64, i / 64))
        .collect()
}

#[test]
fn the_wrist_camera_sees_the_object_and_changes_as_the_arm_moves() {
    let cam = CameraConfig::default();
    let mut centroids = Vec::new();
    for dy in [-0.03, 0.03] {
        let mut scene = GraspScene::new(ObjectKind::Bottle, 5, 0.0, 0.0);
        scene.pose.pos.y += dy;
        let w = scene.world(WorldConfig::default(), 5);
        let mut rgb = Vec::new();
        render(&w, 0, &cam, &mut rgb);
        assert_eq!(rgb.len(), 64 * 64 * 3);
        let px = object_pixels(&rgb, w.objects()[0].spec.colour);
        assert!(px.len() > 100, "{} bottle pixels", px.len());
        let cx = px.iter().map(|p| p.0 as f64).sum::<f64>() / px.len() as f64;
        let cy = px.iter().map(|p| p.1 as f64).sum::<f64>() / px.len() as f64;
        centroids.push((cx, cy, rgb));
    }
    // Moving the object 6 cm moves it in the image.
    let (a, b) = (&centroids[0], &centroids[1]);
    assert!(
        (a.0 - b.0).abs() + (a.1 - b.1).abs() > 3.0,
        "{:?} {:?}",
        (a.0, a.1),
        (b.0, b.1)
    );
    // Moving the arm changes the image.
    let scene = GraspScene::new(ObjectKind::Bottle, 5, 0.0, 0.0);
    let mut w = scene.world(WorldConfig::default(), 5);
    let mut before = Vec::new();
    render(&w, 0, &cam, &mut before);
    lift(&mut w, 0.1, 100);
    let mut after = Vec::new();
    render(&w, 0, &cam, &mut after);
    let changed = before.iter().zip(&after).filter(|(x, y)| x != y).count();
    assert!(changed > 1000, "{changed} bytes changed");
}

#[test]
fn letting_go_high_is_a_drop_and_letting_go_just_above_the_table_is_a_placement() {
    // Lifted 8 cm, then the palm lowered by `lower` and the hand opened.
    let let_go = |lower: f64| {
        let scene = GraspScene::new(ObjectKind::Radish, 2, 0.0, 0.0);
        let mut w = scene.world(WorldConfig::default(), 2);
        close(&mut w, 0.5);
        lift(&mut w, 0.08, 300);
        assert!(w.objects()[0].lift() > 0.07, "{}", w.objects()[0].lift());
        lift(&mut w, -lower, 300);
        let held_at = w.objects()[0].lift();
        w.pair_mut(0).hand.command.copy_from_slice(&open_hand());
        for _ in 0..200 {
            w.step();
        }
        let r = &w.objects()[0];
        assert!(!r.is_held() && r.lift().abs() < 2e-3, "{r:?}");
        (r.dropped, held_at)
    };
    let (dropped, at) = let_go(0.0);
    assert!(dropped && at > 0.07, "{at}");
    let (placed_dropped, at) = let_go(0.075);
    assert!(!placed_dropped && at < 0.01, "{at}");
}

#[test]
fn a_mirrored_link_force_is_the_fingers_contact_force() {
    use nestdex_sim::world::{Mirrored, MirroredObject, MirroredPair};
    let scene =
        nestdex_sim::scene::GraspScene::new(nestdex_sim::objects::ObjectKind::Bottle, 2, 0.0, 0.0);
    let mut world = scene.world(nestdex_sim::world::WorldConfig::default(), 2);
    let names = world.hand_tree().link_names().to_vec();
    let link = |n: &str| names.iter().position(|l| l == n).unwrap();
    let mut links = vec![0.0; names.len()];
    links[link("index_link3")] = 2.5;
    links[link("index_link4")] = 0.5;
    links[link("thumb_link4")] = 4.0;
    let p = &world.pairs()[0];
    let observed = Mirrored {
        pairs: vec![MirroredPair {
            arm_q: p.arm_q.clone(),
            hand_motor: p.hand.motor.clone(),
            hand_link: p.hand.link.clone(),
            hand_torque: p.hand.servo_torque.clone(),
        }],
        objects: vec![MirroredObject {
            pose: world.objects()[0].pose,
            hand: vec![(3, 7.0)],
            hand_links: vec![links],
            table_force: 4.4,
        }],
    };
    world.mirror(&observed);
    // Thumb, index, middle, ring, little.
    let f: Vec<f64> = (0..5).map(|f| world.finger_force(0, f)).collect();
    assert_eq!(f, [4.0, 3.0, 0.0, 0.0, 0.0]);
    // A second period replaces, not adds.
    world.mirror(&observed);
    assert_eq!(world.finger_force(0, 1), 3.0);
}
