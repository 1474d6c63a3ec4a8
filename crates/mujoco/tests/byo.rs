//! The Wuji hand's own MJCF (meshes absent, capsules from the mapping) on MuJoCo, driven by the
//! recorded human hand sequence retargeted with its dex-retargeting vector config.
#![cfg(feature = "engine")]

use std::path::Path;

use nalgebra::Vector3;
use nestdex_mujoco::byo::{HandMapping, Servo, prepare_file};
use nestdex_mujoco::engine::MjHandModel;
use nestdex_retarget::RetargetConfig;
use nestdex_retarget::landmark_csv::LandmarkSequence;
use nestdex_retarget::landmarks::key_vectors;

fn mapping() -> HandMapping {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/wuji_right_mapping.yaml");
    HandMapping::from_yaml_file(&path).unwrap().0
}

#[test]
fn the_wuji_hand_compiles_with_its_meshes_replaced_by_the_mappings_capsules() {
    let Some(shared) = nestdex_testkit::shared_dir("the_wuji_hand_compiles") else {
        return;
    };
    let hand = prepare_file(&shared.join("robots/wuji_hand/right.xml"), &mapping()).unwrap();
    // 52 mesh geoms (a visual and a colliding one per mesh) over 26 meshes, on 21 bodies.
    assert_eq!(hand.removed_geoms, 52);
    assert_eq!(hand.replaced_meshes.len(), 26);
    let model = MjHandModel::new(&hand, 0.01).unwrap();
    let m = model.model();
    assert_eq!((m.nq(), m.nu()), (20, 20));
    assert_eq!(m.ngeom() as usize, hand.added_capsules);
}

#[test]
fn a_hand_whose_meshes_are_missing_and_unmapped_is_refused_naming_the_mesh() {
    let Some(shared) = nestdex_testkit::shared_dir("a_hand_whose_meshes_are_missing") else {
        return;
    };
    let mut m = mapping();
    m.substitutes.remove("right_finger3_link2");
    let e = prepare_file(&shared.join("robots/wuji_hand/right.xml"), &m).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("mesh 'right_finger3_link2'")
            && text.contains("right_finger3_link2.STL")
            && text.contains("body 'right_finger3_link2'"),
        "{text}"
    );
}

/// Tracking of one run: (median RMS error over all frames, p95 over frames where no links
/// touch, frames where links touch, peak |effort|).
struct Tracking {
    median: f64,
    p95_free: f64,
    p95_touching: f64,
    touching: usize,
    peak_effort: f64,
}

fn track(shared: &Path, map: &HandMapping) -> Tracking {
    let dir = shared.join("robots/retarget_configs");
    let (config, _) = RetargetConfig::from_yaml_file(dir.join("wuji_hand_right.yml")).unwrap();
    let tree = config.load_tree(&dir, None).unwrap();
    let solver = config.build(tree).unwrap();
    // The retargeter's joints are the mapping's command order.
    let names: Vec<&str> = solver.tree().dof_names().collect();
    assert_eq!(names, map.joints);
    let hand = prepare_file(&shared.join("robots/wuji_hand/right.xml"), map).unwrap();
    let mut mj = MjHandModel::new(&hand, 0.01).unwrap();
    let lms = LandmarkSequence::read(shared.join("data/human_hand_right_621.csv")).unwrap();
    let mut ws = solver.workspace();
    let mut prev = solver.neutral();
    let mut q = vec![0.0; 20];
    let mut human = vec![Vector3::zeros(); solver.vector_count()];
    let (mut measured, mut effort) = (vec![0.0; 20], vec![0.0; 20]);
    let (mut all, mut free, mut touch) = (Vec::new(), Vec::new(), Vec::new());
    let mut peak_effort: f64 = 0.0;
    for t in 0..lms.len() {
        key_vectors(&lms.landmarks(t).unwrap(), solver.human_pairs(), &mut human);
        solver.solve(&human, &prev, &prev, &mut ws, &mut q).unwrap();
        prev.copy_from_slice(&q);
        // Each frame held for 3 control periods (30 ms), as a 33 Hz hand tracker feeds a
        // 100 Hz loop.
        mj.command(&q).unwrap();
        for _ in 0..3 {
            mj.step().unwrap();
        }
        mj.positions(&mut measured);
        mj.efforts(&mut effort);
        peak_effort = peak_effort.max(effort.iter().map(|e| e.abs()).fold(0.0, f64::max));
        let rms = (q
            .iter()
            .zip(&measured)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            / 20.0)
            .sqrt();
        all.push(rms);
        if mj.contact_count() > 0 {
            touch.push(rms)
        } else {
            free.push(rms)
        }
    }
    let pct = |v: &mut Vec<f64>, p: usize| {
        v.sort_by(f64::total_cmp);
        v[(v.len() * p / 100).min(v.len() - 1)]
    };
    Tracking {
        median: pct(&mut all, 50),
        p95_free: pct(&mut free, 95),
        p95_touching: pct(&mut touch, 95),
        touching: touch.len(),
        peak_effort,
    }
}

#[test]
fn the_retargeted_human_sequence_drives_the_wuji_hand_on_mujoco() {
    let Some(shared) = nestdex_testkit::shared_dir("the_retargeted_human_sequence") else {
        return;
    };
    // The Wuji MJCF's own position actuators (kp 0.2–0.7 N·m/rad).
    let own = track(&shared, &mapping());
    // The mapping's servo instead (kp 4 N·m/rad on every joint).
    let mut stiff = mapping();
    stiff.servo = Some(Servo {
        kp: 4.0,
        kv: 0.03,
        force_limit: None,
    });
    let servo = track(&shared, &stiff);
    for (name, t) in [("own actuators", &own), ("servo kp 4", &servo)] {
        eprintln!(
            "Wuji on MuJoCo, {name}: RMS tracking error median {:.4} rad; p95 {:.4} rad on the frames where no links touch, {:.4} rad on the {} where they do; peak effort {:.3} N·m",
            t.median, t.p95_free, t.p95_touching, t.touching, t.peak_effort
        );
    }
    // Both follow the retargeted commands; the stiffer servo closer; the hand's links touch each
    // other in the sequence's fist, and tracking is worst there.
    assert!(
        own.median < 0.05 && servo.median < own.median,
        "{} {}",
        own.median,
        servo.median
    );
    assert!(servo.p95_free < 0.05, "{}", servo.p95_free);
    assert!(own.touching > 0 && servo.p95_touching > servo.p95_free);
    assert!(
        own.peak_effort <= 0.6494 + 1e-9,
        "the forcerange caps the effort"
    );
}
