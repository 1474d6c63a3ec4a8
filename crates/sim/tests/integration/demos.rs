//! Synthetic hand-skill demonstrations D_in: a contact-aware human demonstrator retargeted onto
//! the simulated hand. Contact stops each finger at an object-dependent posture with rising
//! effort, the cup survives, the bottle stays in the hand when lifted, and a seed fixes a demo
//! bit for bit.

use nestdex_sim::demos::{
    DemoError, HAND_DOF, MAX_HUMAN_SIZE, MIN_HUMAN_SIZE, SkillDemo, SkillDemoConfig, Squeeze,
    skill_demo, skill_demo_with_world, skill_demos,
};
use nestdex_sim::hand_model::HumanModel;
use nestdex_sim::human::HumanSkill;
use nestdex_sim::objects::ObjectKind;
use nestdex_sim::scene::{arm_base, arm_for, palm_ik};
use nestdex_sim::world::World;

const FINGERS: [&str; 5] = ["thumb", "index", "middle", "ring", "little"];

/// Lifts the palm by `dz` (IK) and runs `steps` steps (as in tests/integration/physics.rs).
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

/// Mean of rows `range` of `rows`.
fn mean_rows(rows: &[[f64; HAND_DOF]], range: std::ops::Range<usize>) -> [f64; HAND_DOF] {
    let mut m = [0.0; HAND_DOF];
    let n = range.len() as f64;
    for r in &rows[range] {
        for (a, b) in m.iter_mut().zip(r) {
            *a += b / n;
        }
    }
    m
}

/// Mean whole-hand effort Σ|e| over steps `range`.
fn mean_effort(d: &SkillDemo, range: std::ops::Range<usize>) -> f64 {
    let n = range.len() as f64;
    range.map(|t| d.total_effort(t)).sum::<f64>() / n
}

/// The grasp set with the noise-free, instantly reacting demonstrator (the rule the squeeze
/// margins were measured with; the default human model is tested below).
fn grasp_config(demos: usize, seed: u64) -> SkillDemoConfig {
    let mut c = SkillDemoConfig::grasp();
    c.demos = demos;
    c.seed = seed;
    c.human = HumanModel::immediate();
    c
}

#[test]
fn the_demonstrator_caps_a_finger_one_reaction_time_after_it_touched() {
    let mut config = grasp_config(4, 3);
    config.human = HumanModel {
        hand_noise: 0.0,
        reaction_s: [0.2, 0.2],
        ..HumanModel::default()
    };
    let mut overshoots = 0;
    for i in 0..4 {
        let d = skill_demo(&config, i).unwrap();
        let margin = config.squeeze.margin(d.object);
        // The demo starts at motion onset: its step k is the generator's step k + onset.
        for f in 0..5 {
            let Some(tc) = d.contact_s[f] else { continue };
            let k = (tc * 100.0).round() as usize;
            let at_contact = if k == 0 { 0.0 } else { d.closure[k - 1][f] };
            // Seen 20 steps later: from then on never past the touch + margin.
            let after = d.closure[(k + 20).min(d.len())..].iter().map(|c| c[f]);
            let most = after.fold(0.0, f64::max);
            assert!(
                most <= at_contact + margin + 1e-12,
                "{most} vs {at_contact}"
            );
            // During the reaction time the finger followed the pace past that.
            let during = d.closure[k..(k + 20).min(d.len())].iter().map(|c| c[f]);
            overshoots += usize::from(during.fold(0.0, f64::max) > at_contact + margin);
        }
    }
    assert!(
        overshoots >= 5,
        "{overshoots} fingers overshot while the person reacted"
    );
}

#[test]
fn grasp_demos_stop_at_object_dependent_postures_with_rising_effort() {
    let config = grasp_config(4, 1);
    let t0 = std::time::Instant::now();
    let demos = skill_demos(&config).unwrap();
    eprintln!("4 grasp demos in {:.2?}", t0.elapsed());
    assert_eq!(demos.len(), 4);
    let h = nestdex_kinematics::robots::hand();
    let (lo, hi) = (h.lower_limits(), h.upper_limits());
    let mut finals = Vec::new();
    for (i, d) in demos.iter().enumerate() {
        // Demo i grasps objects[i % 4], with its own demonstrator.
        assert_eq!(d.object, ObjectKind::ALL[i]);
        assert_eq!(d.index, i);
        assert!((MIN_HUMAN_SIZE..MAX_HUMAN_SIZE).contains(&d.human_size));
        let name = d.object.name();

        // Length: from motion onset (the human's reaction delay is dropped) to hold_s after
        // the pace's end, at 100 Hz, starting at t = 0.
        let onset = (d.timing.delay_s * 100.0).floor() as usize;
        let full = d.timing.end_s() + config.hold_s;
        assert!((d.duration_s - (full - onset as f64 / 100.0)).abs() < 1e-12);
        let n = (full * 100.0).round() as usize - onset;
        assert!((230..=340).contains(&n), "{name}: {n} steps");
        for len in [
            d.time.len(),
            d.q.len(),
            d.effort.len(),
            d.commands.len(),
            d.closure.len(),
        ] {
            assert_eq!(len, n, "{name}");
        }
        for (k, t) in d.time.iter().enumerate() {
            assert_eq!(*t, k as f64 / 100.0);
        }
        // Finite read-outs; commands finite and inside the hand's limits.
        for t in 0..n {
            assert!(d.q[t].iter().chain(&d.effort[t]).all(|v| v.is_finite()));
            for j in 0..HAND_DOF {
                let c = d.commands[t][j];
                assert!(
                    c.is_finite() && c >= lo[j] && c <= hi[j],
                    "{name} {t} {j}: {c}"
                );
            }
        }
        assert!(
            d.mean_retarget_error < 0.01,
            "{name}: {}",
            d.mean_retarget_error
        );

        // The demonstrator: a finger that touched never closes past its closure at contact
        // plus the object's squeeze margin; a finger that did not touch closes fully.
        let margin = config.squeeze.margin(d.object);
        for f in 0..5 {
            match d.contact_s[f] {
                Some(tc) => {
                    assert!(d.contact[f]);
                    let k = (tc * 100.0).round() as usize;
                    let at_contact = if k == 0 { 0.0 } else { d.closure[k - 1][f] };
                    let most = d.closure[k..].iter().map(|c| c[f]).fold(0.0, f64::max);
                    assert!(
                        most <= at_contact + margin + 1e-12,
                        "{name} {}: {most} after contact at {at_contact}",
                        FINGERS[f]
                    );
                    assert!(d.closure[n - 1][f] < 0.8, "{name} {}", FINGERS[f]);
                }
                None => {
                    assert!(!d.contact[f]);
                    assert_eq!(d.closure[n - 1][f], 1.0, "{name} {}", FINGERS[f]);
                }
            }
        }

        // Effort rises: free motion at the start, pushing on the object at the end.
        let start = mean_effort(d, 1..6);
        let end = mean_effort(d, n - 10..n);
        let touching = d.final_finger_force.iter().filter(|f| **f > 0.2).count();
        eprintln!(
            "{name:<8} size {:.3}, {n} steps, contact at {:?} s, final finger forces {:.2?} N \
             (total {:.2}, peak {:.2}), effort {start:.3} → {end:.3}, final closure {:.2?}",
            d.human_size,
            d.contact_s,
            d.final_finger_force,
            d.final_normal_force,
            d.peak_force,
            d.closure[n - 1],
        );
        let ratio = if d.object == ObjectKind::Cup {
            2.5
        } else {
            8.0
        };
        assert!(end > ratio * start, "{name}: effort {start} → {end}");
        // The fingers hold the object: the thumb and at least one more finger press on it.
        assert!(
            d.final_finger_force[0] > 0.2,
            "{name}: {:?}",
            d.final_finger_force
        );
        assert!(touching >= 2, "{name}: {:?}", d.final_finger_force);
        assert!(d.final_normal_force > 1.0, "{name}");
        finals.push((d.object, mean_rows(&d.q, n - 10..n)));
    }
    // The bottle is wrapped by every finger; the cup is squeezed gently and not crushed.
    let bottle = &demos[1];
    assert!(
        bottle.final_finger_force.iter().all(|f| *f > 1.0),
        "{:?}",
        bottle.final_finger_force
    );
    assert!(
        bottle.final_normal_force > 15.0,
        "{}",
        bottle.final_normal_force
    );
    let cup = &demos[3];
    assert!(
        !cup.crushed && cup.peak_force < 8.0,
        "cup peak {}",
        cup.peak_force
    );
    assert!(demos.iter().all(|d| !d.crushed));

    // Each object leaves the hand in its own measured posture.
    for i in 0..finals.len() {
        for j in i + 1..finals.len() {
            let d: f64 = finals[i]
                .1
                .iter()
                .zip(&finals[j].1)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            eprintln!(
                "  {} vs {}: {d:.3} rad",
                finals[i].0.name(),
                finals[j].0.name()
            );
            assert!(
                d > 0.25,
                "{} vs {}: {d}",
                finals[i].0.name(),
                finals[j].0.name()
            );
        }
    }
}

#[test]
fn a_seed_fixes_a_demo_bit_for_bit_and_other_seeds_differ() {
    let mut config = SkillDemoConfig::new(HumanSkill::Grasp, vec![ObjectKind::Radish]);
    config.hold_s = 0.2;
    let bits = |d: &SkillDemo| -> Vec<u64> {
        d.q.iter()
            .chain(&d.effort)
            .chain(&d.commands)
            .flat_map(|r| r.iter().map(|v| v.to_bits()))
            .chain(d.time.iter().map(|t| t.to_bits()))
            .collect()
    };
    let a = skill_demo(&config, 0).unwrap();
    let b = skill_demo(&config, 0).unwrap();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a, b);
    // Another seed: another demonstrator, pace and scene.
    config.seed = 1;
    let c = skill_demo(&config, 0).unwrap();
    assert_ne!(a.human_size, c.human_size);
    assert_ne!(a.timing, c.timing);
    assert_ne!(bits(&a), bits(&c));
    // Another index of the same seed differs too, and a demo does not depend on how many are
    // made: demo 1 of a set of two is demo 1 on its own.
    config.demos = 2;
    let set = skill_demos(&config).unwrap();
    assert_eq!(set[0], c);
    assert_ne!(set[1].human_size, c.human_size);
    assert_eq!(set[1], skill_demo(&config, 1).unwrap());
}

#[test]
fn demonstrator_hand_sizes_and_objects_spread_over_the_set() {
    // Object i % len, sizes drawn over 0.9–1.1 (not clustered). Only the demonstrator is
    // needed, so the demos hold for 0 s.
    let mut config = grasp_config(10, 0);
    config.hold_s = 0.0;
    let sizes: Vec<f64> = (0..10)
        .map(|i| {
            assert_eq!(config.object(i), Some(ObjectKind::ALL[i % 4]));
            skill_demo(&config, i).unwrap().human_size
        })
        .collect();
    let lo = sizes.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = sizes.iter().cloned().fold(0.0, f64::max);
    eprintln!("sizes {sizes:.3?}");
    assert!(lo >= MIN_HUMAN_SIZE && hi < MAX_HUMAN_SIZE);
    assert!(hi - lo > 0.1, "sizes {sizes:?}");
}

/// The numbers behind the squeeze margins: 20 grasp demos per object, then an 8 cm lift held
/// for 6 s. `cargo test -p nestdex-sim --test integration demos:: -- --ignored --nocapture`.
#[test]
#[ignore = "a report (about 10 s in a test build), not a check"]
fn report_forces_and_lift_per_object() {
    // NESTDEX_HUMAN=immediate: the noise-free, instantly reacting demonstrator the margins
    // were measured with; otherwise the default human model.
    let immediate = std::env::var("NESTDEX_HUMAN").is_ok_and(|v| v == "immediate");
    for kind in ObjectKind::ALL {
        let mut config = SkillDemoConfig::new(HumanSkill::Grasp, vec![kind]);
        config.demos = 20;
        if immediate {
            config.human = HumanModel::immediate();
        }
        let (mut fin, mut peak, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
        let (mut held, mut crushed, mut slip) = (0, 0, 0.0_f64);
        let mut touched = [0; 5];
        for i in 0..config.demos {
            let (d, mut w) = skill_demo_with_world(&config, i).unwrap();
            let n = d.len();
            fin.push(d.final_normal_force);
            peak.push(d.peak_force);
            ratio.push(mean_effort(&d, n - 10..n) / mean_effort(&d, 1..6));
            crushed += usize::from(d.crushed);
            for (t, c) in touched.iter_mut().zip(d.contact) {
                *t += usize::from(c);
            }
            lift(&mut w, 0.08, 600);
            let o = &w.objects()[0];
            held += usize::from(o.is_held() && o.lift() > 0.07 && !o.crushed);
            slip = slip.max(o.slip);
        }
        let range = |v: &[f64]| {
            let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = v.iter().cloned().fold(0.0, f64::max);
            format!("{lo:.1}–{hi:.1}")
        };
        eprintln!(
            "{:<8} squeeze {:.3}: final force {} N, peak {} N, end/start effort {}×, crushed {crushed}/20, \
             fingers touching (thumb…little) {touched:?}/20, held after lift {held}/20 (max slip {slip:.4} m)",
            kind.name(),
            config.squeeze.margin(kind),
            range(&fin),
            range(&peak),
            range(&ratio),
        );
    }
}

#[test]
fn a_pinch_brings_the_thumb_and_index_onto_the_object() {
    // The thin scallion (the two-stage task's pinch object) and the upright objects are
    // pinched between thumb and index; the lightly curled middle finger stays off the upright
    // ones (it meets the fat radish).
    let mut config = SkillDemoConfig::new(
        HumanSkill::Pinch,
        vec![ObjectKind::Bottle, ObjectKind::Scallion, ObjectKind::Cup],
    );
    config.demos = 3;
    config.hold_s = 0.5;
    for d in skill_demos(&config).unwrap() {
        eprintln!(
            "pinch {:<6}: contact at {:?} s, final finger forces {:.2?} N",
            d.object.name(),
            d.contact_s,
            d.final_finger_force
        );
        assert!(
            d.contact[0] && d.contact[1],
            "{}: {:?}",
            d.object.name(),
            d.contact_s
        );
        assert!(!d.crushed);
        // The middle finger only curls lightly in a pinch: it does not reach an upright object.
        if !d.object.spec().lying {
            assert!(!d.contact[2], "{}: {:?}", d.object.name(), d.contact_s);
        }
    }
}

#[test]
fn without_contact_awareness_the_cup_is_crushed() {
    // The same cup demo with a demonstrator who never notices contact closes fully.
    let mut config = SkillDemoConfig::new(HumanSkill::Grasp, vec![ObjectKind::Cup]);
    config.hold_s = 0.5;
    config.human = HumanModel::immediate();
    let gentle = skill_demo(&config, 0).unwrap();
    config.human.contact_cue = false;
    let blind = skill_demo(&config, 0).unwrap();
    eprintln!(
        "cup peak force: contact-aware {:.2} N, blind {:.2} N",
        gentle.peak_force, blind.peak_force
    );
    assert!(!gentle.crushed && gentle.peak_force < 8.0);
    assert!(blind.crushed && blind.peak_force > 9.0);
    // It touched the cup (the record says so) but did not see it.
    assert!(blind.contact.iter().filter(|c| **c).count() >= 3);
    // A firmer squeeze presses harder.
    config.human.contact_cue = true;
    config.squeeze = Squeeze {
        cup: 0.03,
        ..Squeeze::default()
    };
    let firm = skill_demo(&config, 0).unwrap();
    eprintln!(
        "cup squeeze 0.015 → 0.03: peak {:.2} → {:.2} N, final {:.2} → {:.2} N",
        gentle.peak_force, firm.peak_force, gentle.final_normal_force, firm.final_normal_force
    );
    // Twice the cup's squeeze already crushes it: the margin is what keeps it whole.
    assert!(firm.peak_force > gentle.peak_force + 1.0);
    assert!(firm.crushed);
}

#[test]
fn after_the_demo_the_bottle_stays_in_the_hand_when_lifted() {
    let config = grasp_config(4, 2);
    for i in 0..4 {
        let (d, mut w) = skill_demo_with_world(&config, i).unwrap();
        lift(&mut w, 0.08, 300);
        let o = &w.objects()[0];
        eprintln!(
            "lift {:<8}: held {}, lift {:.3} m, slip {:.4} m, normal force {:.1} N (demo end {:.1} N), crushed {}",
            d.object.name(),
            o.is_held(),
            o.lift(),
            o.slip,
            o.normal_force,
            d.final_normal_force,
            o.crushed
        );
        if matches!(d.object, ObjectKind::Bottle | ObjectKind::Cup) {
            assert!(
                o.is_held() && o.lift() > 0.07,
                "{}: lift {}",
                d.object.name(),
                o.lift()
            );
            assert!(
                o.slip < 1e-3 && !o.dropped && !o.crushed,
                "{}",
                d.object.name()
            );
        }
    }
}

#[test]
fn bad_configurations_are_clear_errors() {
    let mut c = SkillDemoConfig::new(HumanSkill::Grasp, vec![]);
    let e = skill_demo(&c, 0).unwrap_err();
    assert_eq!(e, DemoError::Config("no objects".into()));
    c.objects = vec![ObjectKind::Cup];
    c.hold_s = f64::NAN;
    let e = skill_demos(&c).unwrap_err().to_string();
    assert!(e.contains("hold_s"), "{e}");
    c.hold_s = 1.0;
    c.squeeze.cup = -0.1;
    assert!(
        skill_demo(&c, 0)
            .unwrap_err()
            .to_string()
            .contains("squeeze.cup")
    );
    // A failing step names the demo and the step.
    let e = DemoError::Step {
        index: 3,
        step: 41,
        message: "retargeting: key vector is not finite".into(),
    };
    assert_eq!(
        e.to_string(),
        "skill demo 3, step 41: retargeting: key vector is not finite"
    );
}
