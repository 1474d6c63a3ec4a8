//! `nestdex retarget` end to end on a synthetic sequence with a known answer.

use nalgebra::Vector3;
use nestdex_kinematics::robots;
use nestdex_retarget::RetargetConfig;

use crate::common::run as nestdex;

#[test]
fn retargets_the_robots_own_key_vectors_back_to_its_posture() {
    let dir = std::env::temp_dir().join(format!("nestdex-retarget-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = RetargetConfig::builtin_hand();
    let solver = cfg.build(robots::hand()).unwrap();
    let mut ws = solver.workspace();
    let tree = solver.tree().clone();
    // 30 frames of a slow close; frame 10 has a missing landmark.
    let mut csv = String::from("frame");
    for i in 0..21 {
        csv.push_str(&format!(",x{i},y{i},z{i}"));
    }
    csv.push('\n');
    for t in 0..30 {
        let s = t as f64 / 29.0;
        let q: Vec<f64> = tree
            .dofs()
            .iter()
            .map(|d| d.lower + (0.2 + 0.5 * s) * (d.upper - d.lower))
            .collect();
        let mut v = vec![Vector3::zeros(); solver.vector_count()];
        solver.robot_vectors(&q, &mut ws, &mut v).unwrap();
        let mut lm = [Vector3::zeros(); 21];
        for (x, &(_, task)) in v.iter().zip(solver.human_pairs()) {
            lm[task] = x / cfg.scaling_factor;
        }
        csv.push_str(&t.to_string());
        for (i, p) in lm.iter().enumerate() {
            if t == 10 && i == 8 {
                csv.push_str(",nan,,");
            } else {
                csv.push_str(&format!(",{},{},{}", p.x, p.y, p.z));
            }
        }
        csv.push('\n');
    }
    let frames = dir.join("frames.csv");
    let out = dir.join("joints.csv");
    std::fs::write(&frames, csv).unwrap();
    let (code, stdout, stderr) = nestdex(&[
        "retarget",
        "--keypoints",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--no-filter",
        "--json",
        "--png",
        dir.join("png").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["frames"], 30);
    // Four frames drawn, evenly spaced over the 30 (rows 0, 9, 19, 29), each a PNG.
    let pngs: Vec<&str> = v["pngs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap())
        .collect();
    assert_eq!(pngs.len(), 4, "{v}");
    for (p, f) in pngs.iter().zip([0, 9, 19, 29]) {
        assert!(p.ends_with(&format!("frame_{f:06}.png")), "{p}");
        let bytes = std::fs::read(p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{p}");
        assert!(bytes.len() > 5_000, "{p}: {} bytes", bytes.len());
    }
    assert_eq!(v["skipped"], 1);
    assert!(v["mean_error_m"].as_f64().unwrap() < 2e-3, "{v}");
    assert!(v["median_solve_us"].as_f64().unwrap() > 0.0);
    assert!(v["mean_iterations"].as_f64().unwrap() > 0.0, "{v}");
    assert!(v["unconverged"].as_u64().is_some(), "{v}");
    let written = std::fs::read_to_string(&out).unwrap();
    let mut lines = written.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("frame,thumb_mcp,thumb_abd,thumb_pip,thumb_dip,index_mcp"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 30);
    let dof = tree.dofs().len();
    assert!(header.ends_with(",solved"), "{header}");
    // The skipped frame repeats the previous solution and is marked unsolved.
    assert_eq!(rows[10][1..=dof], rows[9][1..=dof]);
    assert_eq!((rows[9][dof + 1], rows[10][dof + 1]), (1.0, 0.0));
    assert_eq!(rows.iter().filter(|r| r[dof + 1] == 1.0).count(), 29);
    for r in &rows {
        for (q, d) in r[1..].iter().zip(tree.dofs()) {
            assert!(*q >= d.lower && *q <= d.upper);
        }
    }
}

#[test]
fn bad_configs_and_inputs_are_one_line_errors() {
    let dir = std::env::temp_dir().join(format!("nestdex-retarget-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("bad.yml");
    std::fs::write(&cfg, "retargeting:\n  type: position\n  target_origin_link_names: [a]\n  target_task_link_names: [b]\n  target_link_human_indices: [[0], [4]]\n").unwrap();
    let frames = dir.join("f.csv");
    std::fs::write(&frames, "frame,x0\n0,1\n").unwrap();
    let out = dir.join("o.csv");
    let (code, _, err) = nestdex(&[
        "retarget",
        "--config",
        cfg.to_str().unwrap(),
        "--keypoints",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "a bad input file: {err}");
    assert!(
        err.contains("'target_origin_link_names' is not read by position retargeting")
            && err.trim_end().lines().count() == 1,
        "{err}"
    );
    let (code, _, err) = nestdex(&[
        "retarget",
        "--keypoints",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "a bad input file: {err}");
    assert!(err.contains("missing column 'y0'"), "{err}");
    std::fs::write(&cfg, "retargeting:\n  type: vector\n  urdf_path: nowhere.urdf\n  target_origin_link_names: [a]\n  target_task_link_names: [b]\n  target_link_human_indices: [[0], [4]]\n").unwrap();
    let (code, _, err) = nestdex(&[
        "retarget",
        "--config",
        cfg.to_str().unwrap(),
        "--keypoints",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "a bad input file: {err}");
    assert!(err.contains("nowhere.urdf"), "{err}");

    // Landmark files: frame numbers must be whole, non-negative and unique; a file written with
    // semicolons is named as such; landmarks at 1e308 are skipped frames, not solves.
    let mut header = String::from("frame");
    for i in 0..21 {
        header.push_str(&format!(",x{i},y{i},z{i}"));
    }
    let row = |frame: &str, v: f64| {
        let mut r = frame.to_string();
        for i in 0..63 {
            r.push_str(&format!(",{}", v * (1.0 + i as f64 * 0.01)));
        }
        r
    };
    for (frames_rows, needle) in [
        (
            vec![row("0", 0.01), row("0", 0.01)],
            "frame 0 appears again (first on line 2)",
        ),
        (
            vec![row("-1", 0.01)],
            "frame number -1 is not a whole number",
        ),
        (
            vec![row("1.5", 0.01)],
            "frame number 1.5 is not a whole number",
        ),
    ] {
        std::fs::write(
            &frames,
            format!(
                "{header}
{}
",
                frames_rows.join(
                    "
"
                )
            ),
        )
        .unwrap();
        let (code, _, err) = nestdex(&[
            "retarget",
            "--keypoints",
            frames.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 1, "{needle}: {err}");
        assert!(err.contains(needle), "{needle}: {err}");
    }
    std::fs::write(
        &frames,
        format!(
            "{}
{}
",
            header.replace(',', ";"),
            row("0", 0.01).replace(',', ";")
        ),
    )
    .unwrap();
    let (code, _, err) = nestdex(&[
        "retarget",
        "--keypoints",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "a bad input file: {err}");
    assert!(err.contains("separated by semicolons"), "{err}");
    std::fs::write(
        &frames,
        format!(
            "{header}
{}
{}
",
            row("0", 1e308),
            row("1", 1e308)
        ),
    )
    .unwrap();
    let (code, stdout, err) = nestdex(&[
        "retarget",
        "--keypoints",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(
        (v["solved"].as_u64(), v["skipped"].as_u64()),
        (Some(0), Some(2)),
        "{v}"
    );
    let written = std::fs::read_to_string(&out).unwrap();
    assert!(
        written.lines().skip(1).all(|l| l.ends_with(",0")),
        "{written}"
    );

    // URDFs: a vector holding a non-number names its line; no movable joint is named.
    let joint = |kind: &str, xyz: &str| {
        format!(
            "<robot name=\"r\">\n<link name=\"a\"/><link name=\"b\"/>\n<joint name=\"j\" type=\"{kind}\"><parent link=\"a\"/><child link=\"b\"/>\n<origin xyz=\"{xyz}\"/><axis xyz=\"0 0 1\"/><limit lower=\"0\" upper=\"1\" effort=\"1\" velocity=\"1\"/></joint>\n</robot>\n"
        )
    };
    let urdf = dir.join("r.urdf");
    for (text, needle) in [
        (
            joint("revolute", "0 abc 0"),
            "line 4: xyz=\"0 abc 0\": 'abc' is not a number",
        ),
        (joint("fixed", "0 0 0"), "has no movable joint"),
    ] {
        std::fs::write(&urdf, text).unwrap();
        std::fs::write(&frames, format!("{header}\n{}\n", row("0", 0.01))).unwrap();
        let (code, _, err) = nestdex(&[
            "retarget",
            "--urdf",
            urdf.to_str().unwrap(),
            "--keypoints",
            frames.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 1, "{needle}: {err}");
        assert!(err.contains(needle), "{needle}: {err}");
    }
}

#[test]
fn urdf_dir_finds_the_hand_in_dex_retargetings_repository_layout() {
    let Some(shared) = nestdex_testkit::shared_dir("urdf_dir_finds_the_hand") else {
        return;
    };
    // dex-retargeting's layout: configs under configs/teleop/, hands under assets/robots/hands/.
    let root = std::env::temp_dir().join(format!("nestdex-urdf-dir-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let configs = root.join("configs/teleop");
    std::fs::create_dir_all(&configs).unwrap();
    let cfg = configs.join("allegro_hand_right.yml");
    std::fs::copy(
        shared.join("robots/retarget_configs/allegro_hand_right.yml"),
        &cfg,
    )
    .unwrap();
    let hands = root.join("assets/robots/hands");
    std::fs::create_dir_all(&hands).unwrap();
    let allegro = shared.join("robots/allegro_hand");
    let link = hands.join("allegro_hand");
    std::os::unix::fs::symlink(&allegro, &link).unwrap();
    let frames = shared.join("data/human_hand_right_621.csv");
    let out = root.join("joints.csv");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "retarget",
            "--config",
            cfg.to_str().unwrap(),
            "--keypoints",
            frames.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--json",
        ];
        args.extend_from_slice(extra);
        nestdex(&args)
    };
    // Without --urdf-dir the hand is not beside the config.
    let (code, _, err) = run(&[]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("allegro_hand_right.urdf"), "{err}");
    // With it, the 621 frames retarget onto the 16 Allegro joints.
    let (code, stdout, err) = run(&["--urdf-dir", hands.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["frames"], 621, "{v}");
    assert_eq!(v["joints"].as_array().unwrap().len(), 16, "{v}");
    // It is a way to find the config's urdf_path, so it does not combine with --urdf.
    let (code, _, _) = run(&["--urdf-dir", "x", "--urdf", "y.urdf"]);
    assert_eq!(code, 2);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn dex_retargetings_position_and_dexpilot_configs_run_as_they_ship() {
    let Some(shared) = nestdex_testkit::shared_dir("position_and_dexpilot_configs") else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("nestdex-retarget-kinds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let frames = shared.join("data/human_hand_right_621.csv");
    for name in [
        "allegro_hand_right_position.yml",
        "leap_hand_right_position.yml",
        "allegro_hand_right_dexpilot.yml",
        "leap_hand_right_dexpilot.yml",
    ] {
        let out = dir.join(format!("{name}.csv"));
        let cfg = shared.join("robots/retarget_configs").join(name);
        let (code, stdout, err) = nestdex(&[
            "retarget",
            "--config",
            cfg.to_str().unwrap(),
            "--keypoints",
            frames.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(code, 0, "{name}: {err}");
        let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
        assert_eq!(
            (v["frames"].as_u64(), v["solved"].as_u64()),
            (Some(621), Some(621)),
            "{name}: {v}"
        );
        assert_eq!(v["joints"].as_array().unwrap().len(), 16, "{name}: {v}");
        // Mean residual: centimetres (position targets are unscaled human landmarks, and the
        // Allegro hand is about 1.6 times a human hand).
        let e = v["mean_error_m"].as_f64().unwrap();
        assert!(e > 0.0 && e < 0.1, "{name}: {e}");
        let rows = std::fs::read_to_string(&out).unwrap().lines().count();
        assert_eq!(rows, 622, "{name}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
