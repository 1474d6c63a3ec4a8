//! One warm-started retargeting frame: the project's 20-DoF hand, 15 key vectors, the recorded
//! human sequence (`../shared/data/human_hand_right_621.csv`; a synthetic closing sequence when
//! it is absent); and, when `../shared` is there, the same sequence on the Wuji, Allegro and LEAP
//! hands with dex-retargeting's vector configs (`benches/peers/retarget.sh` compares those with
//! dex-retargeting itself).

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use nestdex_kinematics::robots;
use nestdex_retarget::RetargetConfig;
use nestdex_retarget::landmarks::{Landmarks, key_vectors, landmarks_from_flat};
use std::hint::black_box;

fn recorded() -> Option<Vec<Landmarks>> {
    let path = nestdex_testkit::shared_dir("retarget bench")?.join("data/human_hand_right_621.csv");
    let text = std::fs::read_to_string(path).ok()?;
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .skip(1)
                .filter_map(|c| c.parse().ok())
                .collect();
            landmarks_from_flat(&v)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let cfg = RetargetConfig::builtin_hand();
    let solver = cfg.build(robots::hand()).unwrap();
    let mut ws = solver.workspace();
    let frames: Vec<Vec<Vector3<f64>>> = match recorded() {
        Some(lms) => lms
            .iter()
            .map(|lm| {
                let mut v = vec![Vector3::zeros(); solver.vector_count()];
                key_vectors(lm, solver.human_pairs(), &mut v);
                v
            })
            .collect(),
        None => {
            // Synthetic: the robot's own key vectors along a closing motion.
            let tree = solver.tree().clone();
            (0..600)
                .map(|t| {
                    let s = 0.5 - 0.5 * (t as f64 * 0.02).cos();
                    let q: Vec<f64> = tree
                        .dofs()
                        .iter()
                        .map(|d| d.lower.max(-0.2) + s * (d.upper.min(1.2) - d.lower.max(-0.2)))
                        .collect();
                    let mut v = vec![Vector3::zeros(); solver.vector_count()];
                    let mut w = solver.workspace();
                    solver.robot_vectors(&q, &mut w, &mut v).unwrap();
                    v.iter().map(|x| x / 1.05).collect()
                })
                .collect()
        }
    };
    let mut last = solver.neutral();
    let mut q = last.clone();
    // Warm up along the sequence once so every measured frame is warm-started.
    for f in &frames {
        solver.solve(f, &last, &last, &mut ws, &mut q).unwrap();
        last.copy_from_slice(&q);
    }
    let mut k = 0;
    c.bench_function("retarget_frame_warm_20dof_15vectors", |b| {
        b.iter(|| {
            let f = &frames[k % frames.len()];
            k += 1;
            let r = solver
                .solve(black_box(f), &last, &last, &mut ws, &mut q)
                .unwrap();
            last.copy_from_slice(&q);
            black_box(r.objective)
        })
    });
}

/// The recorded sequence on the shared hands, through their dex-retargeting vector configs.
fn bench_shared_hands(c: &mut Criterion) {
    let (Some(shared), Some(lms)) = (nestdex_testkit::shared_dir("retarget bench"), recorded())
    else {
        return;
    };
    let dir = shared.join("robots/retarget_configs");
    for (name, label) in [
        ("wuji_hand_right.yml", "wuji"),
        ("allegro_hand_right.yml", "allegro"),
        ("leap_hand_right.yml", "leap"),
    ] {
        let (cfg, cfg_dir) = RetargetConfig::from_yaml_file(dir.join(name)).unwrap();
        let mut seq = cfg
            .build_sequence(cfg.load_tree(&cfg_dir, None).unwrap())
            .unwrap();
        let mut k = 0;
        c.bench_function(&format!("retarget_frame_recorded_{label}"), |b| {
            b.iter(|| {
                if k % lms.len() == 0 {
                    seq.reset();
                }
                let r = seq.step(Some(black_box(&lms[k % lms.len()]))).unwrap();
                k += 1;
                black_box(r)
            })
        });
    }
}

criterion_group!(benches, bench, bench_shared_hands);
criterion_main!(benches);
