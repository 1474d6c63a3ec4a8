//! Multi-view triangulation against synthetic rigs: exact and noisy views, outlier views,
//! missing and invalid detections, cheirality, camera files, allocation, and a property test.

use nalgebra::{Matrix3, Vector3};
use nestdex_retarget::camera::{Camera, CameraError, CameraSet, FileFormat, ImageSize, Intrinsics};
use nestdex_retarget::triangulate::{
    Detection, LandmarkStatus, Triangulation, TriangulationError, Triangulator, TriangulatorConfig,
};
use nestdex_testkit::CountingAllocator;
use proptest::prelude::*;
use std::path::PathBuf;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

/// SplitMix64 with Box–Muller normals: deterministic noise without a rand crate.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// A right hand, 21 MediaPipe-ordered landmarks in metres: wrist at the origin, fingers along
/// +y, palm facing −z, fingers slightly curled towards the palm.
fn hand() -> Vec<Vector3<f64>> {
    let mut pts = vec![Vector3::zeros()];
    // (base x, base y, splay angle from +y, segment lengths, flexion per joint)
    let fingers: [(f64, f64, f64, [f64; 3], f64); 5] = [
        (0.022, 0.025, -0.9, [0.040, 0.033, 0.028], 0.25), // thumb: CMC, MCP, IP, TIP
        (0.025, 0.090, -0.10, [0.045, 0.026, 0.022], 0.30), // index
        (0.005, 0.092, 0.00, [0.050, 0.030, 0.024], 0.35), // middle
        (-0.014, 0.087, 0.10, [0.046, 0.028, 0.023], 0.40), // ring
        (-0.030, 0.078, 0.22, [0.036, 0.021, 0.020], 0.45), // pinky
    ];
    for (bx, by, splay, lengths, flex) in fingers {
        let mut p = Vector3::new(bx, by, 0.0);
        pts.push(p);
        let mut phi: f64 = 0.0;
        for l in lengths {
            phi += flex;
            let d = Vector3::new(splay.sin() * phi.cos(), splay.cos() * phi.cos(), phi.sin());
            p += d * l;
            pts.push(p);
        }
    }
    pts
}

const HAND_CENTRE: [f64; 3] = [0.0, 0.08, 0.02];

/// Four cameras 0.6 m from the hand centre, from the palm side, both flanks and the back.
fn rig() -> Vec<Camera> {
    let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0).unwrap();
    let c = Vector3::from(HAND_CENTRE);
    [
        [0.3, -0.2, -1.0],
        [1.0, 0.1, -0.2],
        [-1.0, 0.3, -0.3],
        [0.2, 0.4, 1.0],
    ]
    .iter()
    .map(|d| {
        let eye = c + Vector3::from(*d).normalize() * 0.6;
        Camera::look_at(k, eye, c, Vector3::y()).unwrap()
    })
    .collect()
}

/// Exact detections (`views[i][l]`), `None` where a point does not project.
fn detect(cams: &[Camera], pts: &[Vector3<f64>]) -> Vec<Vec<Option<Detection>>> {
    cams.iter()
        .map(|c| {
            pts.iter()
                .map(|p| c.project(p).map(|q| Detection::new(q.x, q.y, 1.0)))
                .collect()
        })
        .collect()
}

fn add_noise(views: &mut [Vec<Option<Detection>>], sigma: f64, rng: &mut Rng) {
    for d in views.iter_mut().flatten().flatten() {
        d.u += sigma * rng.normal();
        d.v += sigma * rng.normal();
    }
}

fn errors(out: &Triangulation, truth: &[Vector3<f64>]) -> Vec<f64> {
    out.landmarks
        .iter()
        .zip(truth)
        .map(|(l, p)| (l.point.expect("landmark triangulated") - p).norm())
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn no_refine() -> TriangulatorConfig {
    TriangulatorConfig {
        refine: false,
        ..Default::default()
    }
}

#[test]
fn exact_views_recover_the_hand() {
    let (cams, pts) = (rig(), hand());
    assert_eq!(pts.len(), 21);
    let views = detect(&cams, &pts);
    for cfg in [TriangulatorConfig::default(), no_refine()] {
        let mut tri = Triangulator::new(&cams, cfg).unwrap();
        let out = tri.triangulate(&views).unwrap();
        let max = errors(&out, &pts).into_iter().fold(0.0, f64::max);
        println!(
            "exact views (refine {}): max 3-D error {max:.2e} m",
            cfg.refine
        );
        assert!(max < 1e-9, "{max}");
        assert_eq!(out.triangulated_count(), 21);
        assert_eq!((out.invalid_detections, out.rejected_views), (0, 0));
        for l in &out.landmarks {
            assert_eq!(l.status, LandmarkStatus::Triangulated);
            assert_eq!(l.views_used.len(), 4);
            assert!(l.rms_px.unwrap() < 1e-6);
        }
    }
}

/// σ = 1 px at f = 600 px and 0.6 m is a 1 mm lateral error per view; four views from different
/// sides constrain each axis with 2–4 views, so each coordinate errs by ~0.5–0.7 mm and the
/// 3-D error norm averages ~1 mm. The bound, 3 mm, is three times that.
#[test]
fn one_pixel_noise_gives_millimetre_errors() {
    let (cams, pts) = (rig(), hand());
    let mut rng = Rng(7);
    let mut dlt = Triangulator::new(&cams, no_refine()).unwrap();
    let mut lm = Triangulator::new(&cams, TriangulatorConfig::default()).unwrap();
    let (mut e_dlt, mut e_lm) = (Vec::new(), Vec::new());
    for _ in 0..100 {
        let mut views = detect(&cams, &pts);
        add_noise(&mut views, 1.0, &mut rng);
        let a = dlt.triangulate(&views).unwrap();
        let b = lm.triangulate(&views).unwrap();
        assert_eq!((a.triangulated_count(), b.triangulated_count()), (21, 21));
        assert_eq!(b.rejected_views, 0);
        for (x, y) in a.landmarks.iter().zip(&b.landmarks) {
            // Refinement only takes steps that lower the (here unweighted) pixel error.
            assert!(y.rms_px.unwrap() <= x.rms_px.unwrap() + 1e-12);
        }
        e_dlt.extend(errors(&a, &pts));
        e_lm.extend(errors(&b, &pts));
    }
    let (m_dlt, m_lm) = (mean(&e_dlt), mean(&e_lm));
    println!(
        "1-px noise, 4 views, 2100 landmarks: mean 3-D error DLT {:.3} mm, refined {:.3} mm",
        m_dlt * 1e3,
        m_lm * 1e3
    );
    assert!(m_lm < 3e-3 && m_dlt < 3e-3);
    assert!(m_lm <= m_dlt * 1.01, "refinement made it worse");
}

#[test]
fn grossly_wrong_view_is_rejected() {
    let (cams, pts) = (rig(), hand());
    let mut rng = Rng(11);
    let mut tri = Triangulator::new(&cams, TriangulatorConfig::default()).unwrap();
    let (mut e4, mut e3) = (Vec::new(), Vec::new());
    for _ in 0..20 {
        let mut views = detect(&cams, &pts);
        add_noise(&mut views, 1.0, &mut rng);
        let mut three = views.clone();
        three[2].iter_mut().for_each(|d| *d = None);
        for d in views[2].iter_mut().flatten() {
            d.u += 80.0;
        }
        let out = tri.triangulate(&views).unwrap();
        assert_eq!(out.triangulated_count(), 21);
        assert_eq!(out.rejected_views, 21);
        for l in &out.landmarks {
            assert!(l.views_detected.contains(2));
            assert!(!l.views_used.contains(2), "outlier view used: {l:?}");
            assert_eq!(l.views_used.len(), 3);
        }
        e4.extend(errors(&out, &pts));
        e3.extend(errors(&tri.triangulate(&three).unwrap(), &pts));
    }
    let (m4, m3) = (mean(&e4), mean(&e3));
    println!(
        "80-px outlier view: mean 3-D error {:.3} mm (3 good views alone {:.3} mm)",
        m4 * 1e3,
        m3 * 1e3
    );
    // The same three views are used, so the solutions agree to rounding.
    assert!((m4 - m3).abs() < 1e-9, "{m4} vs {m3}");
}

#[test]
fn single_outlier_detection_is_rejected() {
    let (cams, pts) = (rig(), hand());
    let mut views = detect(&cams, &pts);
    if let Some(d) = views[1][8].as_mut() {
        d.v -= 40.0;
    }
    let mut tri = Triangulator::new(&cams, TriangulatorConfig::default()).unwrap();
    let out = tri.triangulate(&views).unwrap();
    assert_eq!(out.rejected_views, 1);
    assert_eq!(
        out.landmarks[8].views_used.iter().collect::<Vec<_>>(),
        [0, 2, 3]
    );
    assert!((out.landmarks[8].point.unwrap() - pts[8]).norm() < 1e-9);
}

#[test]
fn too_few_views_and_invalid_detections_are_missing() {
    let (cams, pts) = (rig(), hand());
    let mut views = detect(&cams, &pts);
    // Landmark 3: seen by view 0 only.
    for v in &mut views[1..] {
        v[3] = None;
    }
    // Landmark 4: NaN in view 1, confidence 0 in view 2 (missing, not invalid).
    views[1][4] = Some(Detection::new(f64::NAN, 100.0, 1.0));
    if let Some(d) = views[2][4].as_mut() {
        d.confidence = 0.0;
    }
    // Landmark 5: infinite in view 0, confidence out of range in view 1, NaN confidence in
    // view 2: only view 3 is left.
    views[0][5] = Some(Detection::new(f64::INFINITY, 0.0, 1.0));
    views[1][5] = views[1][5].map(|d| Detection {
        confidence: 1.5,
        ..d
    });
    views[2][5] = views[2][5].map(|d| Detection {
        confidence: f64::NAN,
        ..d
    });
    // Landmark 6: low confidence in two views, below min_confidence.
    for v in &mut views[..2] {
        v[6] = v[6].map(|d| Detection {
            confidence: 0.2,
            ..d
        });
    }
    let cfg = TriangulatorConfig {
        min_confidence: 0.3,
        ..Default::default()
    };
    let mut tri = Triangulator::new(&cams, cfg).unwrap();
    let out = tri.triangulate(&views).unwrap();
    assert_eq!(out.invalid_detections, 4);
    let l3 = &out.landmarks[3];
    assert_eq!(
        (l3.point, l3.status, l3.rms_px),
        (None, LandmarkStatus::TooFewViews, None)
    );
    assert_eq!(l3.views_detected.iter().collect::<Vec<_>>(), [0]);
    assert!(l3.views_used.is_empty());
    let l4 = &out.landmarks[4];
    assert_eq!(l4.views_used.iter().collect::<Vec<_>>(), [0, 3]);
    assert!((l4.point.unwrap() - pts[4]).norm() < 1e-9);
    assert_eq!(out.landmarks[5].status, LandmarkStatus::TooFewViews);
    assert_eq!(
        out.landmarks[6].views_used.iter().collect::<Vec<_>>(),
        [2, 3]
    );
    assert_eq!(out.triangulated_count(), 19);
    // Every other landmark is unaffected.
    for (i, l) in out.landmarks.iter().enumerate() {
        if ![3, 5].contains(&i) {
            assert!((l.point.unwrap() - pts[i]).norm() < 1e-9, "landmark {i}");
        }
    }
}

/// The pixel where a point behind the camera would land if the sign of the depth were ignored:
/// consistent with the DLT equations, but physically impossible.
fn mirrored_pixel(cam: &Camera, p: &Vector3<f64>) -> Detection {
    let c = cam.to_camera(p);
    assert!(c.z < 0.0);
    let (u, v) = cam.intrinsics().denormalize(c.x / c.z, c.y / c.z);
    Detection::new(u, v, 1.0)
}

#[test]
fn points_behind_a_camera_are_not_used() {
    let (mut cams, pts) = (rig(), hand());
    // A fifth camera in front of the palm camera, facing away from the hand.
    let k = *cams[0].intrinsics();
    let c = Vector3::from(HAND_CENTRE);
    let eye = c + Vector3::new(0.1, 0.0, -0.4);
    cams.push(Camera::look_at(k, eye, eye + (eye - c), Vector3::y()).unwrap());
    let mut views = detect(&cams, &pts);
    // project() refuses points behind the camera.
    assert!(views[4].iter().all(Option::is_none));
    let mut tri = Triangulator::new(&cams, TriangulatorConfig::default()).unwrap();
    let out = tri.triangulate(&views).unwrap();
    assert_eq!(out.triangulated_count(), 21);
    // A detector that reports the mirrored pixel anyway: the view is rejected by cheirality.
    views[4] = pts
        .iter()
        .map(|p| Some(mirrored_pixel(&cams[4], p)))
        .collect();
    let out = tri.triangulate(&views).unwrap();
    assert_eq!(out.rejected_views, 21);
    for (l, p) in out.landmarks.iter().zip(&pts) {
        assert!(!l.views_used.contains(4) && l.views_used.len() == 4);
        assert!((l.point.unwrap() - p).norm() < 1e-9);
    }
    // With only the palm camera and the backwards one, the landmark is missing.
    let pair = [cams[0].clone(), cams[4].clone()];
    let mut tri = Triangulator::new(&pair, TriangulatorConfig::default()).unwrap();
    let dets = [
        pair[0]
            .project(&pts[0])
            .map(|q| Detection::new(q.x, q.y, 1.0)),
        Some(mirrored_pixel(&pair[1], &pts[0])),
    ];
    let l = tri.triangulate_point(&dets).unwrap();
    assert_eq!((l.point, l.status), (None, LandmarkStatus::BehindCamera));
}

#[test]
fn two_views_that_disagree_are_missing() {
    let (cams, pts) = (rig(), hand());
    let mut tri = Triangulator::new(&cams[..2], TriangulatorConfig::default()).unwrap();
    let mut dets: Vec<_> = cams[..2]
        .iter()
        .map(|c| c.project(&pts[10]).map(|q| Detection::new(q.x, q.y, 1.0)))
        .collect();
    assert!(tri.triangulate_point(&dets).unwrap().point.is_some());
    // 60 px along the vertical: with these two side cameras not along an epipolar line.
    if let Some(d) = dets[0].as_mut() {
        d.v += 60.0;
    }
    let l = tri.triangulate_point(&dets).unwrap();
    assert_eq!((l.point, l.status), (None, LandmarkStatus::Inconsistent));
}

#[test]
fn any_landmark_count_and_shape_errors() {
    let cams = rig();
    let mut tri = Triangulator::new(&cams, TriangulatorConfig::default()).unwrap();
    let pts: Vec<_> = hand().into_iter().take(5).collect();
    let out = tri.triangulate(&detect(&cams, &pts)).unwrap();
    assert_eq!(out.landmarks.len(), 5);
    let empty: Vec<Vec<Option<Detection>>> = vec![Vec::new(); 4];
    assert!(tri.triangulate(&empty).unwrap().landmarks.is_empty());
    let mut views = detect(&cams, &pts);
    views[2].pop();
    let e = tri.triangulate(&views).unwrap_err();
    assert_eq!(
        e.to_string(),
        "detections of view 2: expected 5 landmarks (as in view 0), got 4"
    );
    let e = tri.triangulate(&views[..3]).unwrap_err();
    assert_eq!(
        e,
        TriangulationError::ViewCount {
            expected: 4,
            got: 3
        }
    );
    // Fixed-size arrays work as input too.
    let arr: [[Option<Detection>; 1]; 4] = [[None]; 4];
    assert_eq!(
        tri.triangulate(&arr).unwrap().landmarks[0].status,
        LandmarkStatus::TooFewViews
    );
}

#[test]
fn triangulating_a_frame_allocates_nothing() {
    let (cams, pts) = (rig(), hand());
    let mut views = detect(&cams, &pts);
    add_noise(&mut views, 1.0, &mut Rng(3));
    for d in views[1].iter_mut().flatten() {
        d.u += 80.0;
    }
    views[1][2] = Some(Detection::new(f64::NAN, 0.0, 1.0));
    let mut tri = Triangulator::new(&cams, TriangulatorConfig::default()).unwrap();
    let mut out = Triangulation::with_capacity(21);
    let n = CountingAllocator::count_in(|| {
        for _ in 0..10 {
            tri.triangulate_into(&views, &mut out).unwrap();
        }
    });
    assert_eq!(n, 0);
    assert_eq!(out.triangulated_count(), 21);
    assert_eq!((out.invalid_detections, out.rejected_views), (1, 20));
}

// ---- camera files ----

fn temp_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "nestdex-triangulation-{test}-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn sample_set() -> CameraSet {
    let mut set = CameraSet::new();
    for (i, c) in rig().into_iter().enumerate() {
        let size = (i % 2 == 0).then_some(ImageSize {
            width: 640,
            height: 480,
        });
        set.push(format!("cam{i}"), c, size).unwrap();
    }
    set
}

#[test]
fn camera_files_round_trip() {
    let dir = temp_dir("round-trip");
    let set = sample_set();
    let pts = hand();
    for name in ["cams.json", "cams.yaml", "cams.yml"] {
        let path = dir.join(name);
        set.save(&path).unwrap();
        let back = CameraSet::load(&path).unwrap();
        assert_eq!(back.names(), set.names());
        assert_eq!(back.image_size(0), set.image_size(0));
        assert_eq!(back.image_size(1), None);
        for (a, b) in set.cameras().iter().zip(back.cameras()) {
            for p in &pts {
                let (pa, pb) = (a.project(p).unwrap(), b.project(p).unwrap());
                assert!((pa - pb).norm() < 1e-9, "{name}: {pa} vs {pb}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn camera_to_world_convention_matches_look_at() {
    let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0).unwrap();
    let cam = Camera::look_at(
        k,
        Vector3::new(-0.6, 0.0, 0.0),
        Vector3::zeros(),
        Vector3::z(),
    )
    .unwrap();
    let yaml = "cameras:
  - name: left
    intrinsics: { fx: 600, fy: 600, cx: 320, cy: 240 }
    extrinsics:
      convention: camera_to_world
      rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
      translation: [-0.6, 0.0, 0.0]
";
    let set = CameraSet::from_str_as(yaml, FileFormat::Yaml).unwrap();
    let loaded = set.get("left").unwrap();
    assert!((loaded.rotation() - cam.rotation()).norm() < 1e-15);
    assert!((loaded.translation() - cam.translation()).norm() < 1e-15);
    assert_eq!(set.index_of("left"), Some(0));
}

fn json_with(rotation: &str, convention: &str) -> String {
    format!(
        r#"{{"cameras": [
  {{"name": "good", "intrinsics": {{"fx": 600, "fy": 600, "cx": 320, "cy": 240}},
    "extrinsics": {{"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0, 0, 1]}}}},
  {{"name": "skewed", "intrinsics": {{"fx": 600, "fy": 600, "cx": 320, "cy": 240}},
    "extrinsics": {{"convention": "{convention}", "rotation": {rotation}, "translation": [0, 0, 1]}}}}
]}}"#
    )
}

#[test]
fn camera_file_errors_name_the_problem() {
    let dir = temp_dir("errors");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let msg = |p: &PathBuf| CameraSet::load(p).unwrap_err().to_string();

    // Malformed JSON: the file and the position.
    let p = write("broken.json", r#"{"cameras": [ {"name": "a", "#);
    let e = msg(&p);
    assert!(e.contains("broken.json") && e.contains("line"), "{e}");

    // Non-orthonormal rotation: file, camera and field.
    let p = write(
        "skewed.json",
        &json_with("[[1,0.1,0],[0,1,0],[0,0,1]]", "world_to_camera"),
    );
    let e = msg(&p);
    assert!(
        e.contains("skewed.json: camera 'skewed': rotation is not orthonormal"),
        "{e}"
    );
    assert!(matches!(CameraSet::load(&p), Err(CameraError::File { .. })));

    // Unknown convention value: file, camera and the value.
    let p = write(
        "convention.json",
        &json_with("[[1,0,0],[0,1,0],[0,0,1]]", "sideways"),
    );
    let e = msg(&p);
    assert!(
        e.contains("convention.json: camera 'skewed': unknown variant `sideways`"),
        "{e}"
    );

    // The same in YAML.
    let yaml = "cameras:
  - name: top
    intrinsics: { fx: 600, fy: 600, cx: 320, cy: 240 }
    extrinsics: { convention: sideways, rotation: [[1,0,0],[0,1,0],[0,0,1]], translation: [0,0,1] }
";
    let p = write("convention.yaml", yaml);
    let e = msg(&p);
    assert!(
        e.contains("convention.yaml: camera 'top': ") && e.contains("sideways"),
        "{e}"
    );

    // Unknown key, negative focal length, missing height, duplicate names.
    let p = write(
        "typo.yml",
        &yaml.replace("convention: sideways, ", "skew: 0, "),
    );
    let e = msg(&p);
    assert!(e.contains("camera 'top'") && e.contains("skew"), "{e}");
    let p = write(
        "fx.yaml",
        &yaml
            .replace("convention: sideways, ", "")
            .replace("fx: 600", "fx: -600"),
    );
    assert!(
        msg(&p).contains("fx.yaml: camera 'top': fx = -600 is invalid"),
        "{}",
        msg(&p)
    );
    let p = write(
        "size.yaml",
        &yaml
            .replace("convention: sideways, ", "")
            .replace("  - name: top\n", "  - name: top\n    width: 640\n"),
    );
    assert!(msg(&p).contains("camera 'top': image size needs both width and height"));
    let good = "  - name: top
    intrinsics: { fx: 600, fy: 600, cx: 320, cy: 240 }
    extrinsics: { rotation: [[1,0,0],[0,1,0],[0,0,1]], translation: [0,0,1] }
";
    let p = write("dup.yaml", &format!("cameras:\n{good}{good}"));
    assert_eq!(
        msg(&p),
        format!("{}: duplicate camera name 'top'", p.display())
    );

    // Unsupported extension and missing file name the path.
    let p = write("cams.toml", "");
    assert!(msg(&p).contains("cams.toml: unsupported camera file extension"));
    let p = dir.join("absent.json");
    assert!(msg(&p).starts_with(&format!("cannot read camera file {}", p.display())));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn camera_constructors_validate() {
    let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0).unwrap();
    let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
    assert!(Camera::new(k, r, Vector3::new(0.0, 0.0, 0.6)).is_ok());
    let scaled = r * 1.001;
    let e = Camera::new(k, scaled, Vector3::zeros()).unwrap_err();
    assert!(matches!(e, CameraError::NotARotation { .. }), "{e}");
    assert!(Camera::from_pose(k, scaled, Vector3::zeros()).is_err());
}

// ---- property test ----

fn unit(theta: f64, phi: f64) -> Vector3<f64> {
    Vector3::new(phi.cos() * theta.cos(), phi.cos() * theta.sin(), phi.sin())
}

prop_compose! {
    fn camera_strategy()(
        theta in 0.0..std::f64::consts::TAU,
        phi in -1.2f64..1.2,
        dist in 0.3f64..2.0,
        f in 300.0f64..1500.0,
        aspect in 0.9f64..1.1,
        cx in 200.0f64..800.0,
        cy in 150.0f64..600.0,
        aim in proptest::array::uniform3(-0.05f64..0.05),
        roll in 0.0..std::f64::consts::TAU,
    ) -> (Vector3<f64>, f64, Intrinsics, Vector3<f64>, Vector3<f64>) {
        let k = Intrinsics { fx: f, fy: f * aspect, cx, cy };
        (unit(theta, phi), dist, k, Vector3::from(aim), unit(roll, 0.3))
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn exact_projections_recover_the_point(
        specs in proptest::collection::vec(camera_strategy(), 2..7),
        target in proptest::array::uniform3(-5.0f64..5.0),
        offset in proptest::array::uniform3(-0.08f64..0.08),
        refine in any::<bool>(),
    ) {
        let target = Vector3::from(target);
        let point = target + Vector3::from(offset);
        let mut cams = Vec::new();
        for (dir, dist, k, aim, up) in &specs {
            let eye = target + dir * *dist;
            let cam = Camera::look_at(*k, eye, target + aim, *up);
            prop_assume!(cam.is_ok());
            cams.push(cam.unwrap());
        }
        // Well posed: in front of every camera, and some pair of rays at least 10° apart.
        prop_assume!(cams.iter().all(|c| c.depth(&point) > 0.1));
        let rays: Vec<_> = cams.iter().map(|c| (point - c.centre()).normalize()).collect();
        let widest = rays
            .iter()
            .flat_map(|a| rays.iter().map(move |b| a.dot(b)))
            .fold(1.0f64, f64::min);
        prop_assume!(widest < 10f64.to_radians().cos());
        let dets: Vec<_> = cams
            .iter()
            .map(|c| c.project(&point).map(|q| Detection::new(q.x, q.y, 1.0)))
            .collect();
        let cfg = TriangulatorConfig { refine, ..Default::default() };
        let mut tri = Triangulator::new(&cams, cfg).unwrap();
        let l = tri.triangulate_point(&dets).unwrap();
        let x = l.point.expect("well-posed point triangulated");
        let err = (x - point).norm();
        prop_assert!(err <= 1e-8 * point.norm().max(1.0), "error {err} at |X| = {}", point.norm());
        prop_assert_eq!(l.views_used.len(), cams.len());
    }
}
