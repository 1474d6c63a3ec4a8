//! Multi-view triangulation of a synthetic right hand seen by four calibrated cameras.
//!
//! A 21-landmark right hand (MediaPipe order, metres) is built procedurally, posed in the world
//! and projected into four 640 × 480 cameras (f = 600 px) placed about 0.6 m around it. The
//! example prints the 3-D error of the triangulated landmarks with exact detections, with 1-px
//! Gaussian noise, and with one camera off by 80 px (which is rejected).
//!
//! Run: `cargo run --example triangulate`

use nalgebra::{Rotation3, Vector3};
use nestdex::retarget::camera::{Camera, CameraSet, ImageSize, Intrinsics};
use nestdex::retarget::triangulate::{Detection, Triangulation, Triangulator, TriangulatorConfig};

/// A right hand in its own frame: wrist at the origin, fingers along +y, palm facing −z,
/// thumb on the +x side, fingers slightly curled.
fn right_hand() -> Vec<Vector3<f64>> {
    let mut pts = vec![Vector3::zeros()];
    // (base x, base y, splay from +y in rad, segment lengths, flexion per joint in rad)
    let fingers: [(f64, f64, f64, [f64; 3], f64); 5] = [
        (0.022, 0.025, -0.9, [0.040, 0.033, 0.028], 0.25), // thumb CMC → tip
        (0.025, 0.090, -0.10, [0.045, 0.026, 0.022], 0.30), // index MCP → tip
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
            let (s, c) = splay.sin_cos();
            p += Vector3::new(s * phi.cos(), c * phi.cos(), phi.sin()) * l;
            pts.push(p);
        }
    }
    pts
}

/// SplitMix64 + Box–Muller: deterministic Gaussian noise.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (((z ^ (z >> 31)) >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

fn detect(cams: &CameraSet, pts: &[Vector3<f64>]) -> Vec<Vec<Option<Detection>>> {
    cams.cameras()
        .iter()
        .map(|c| {
            pts.iter()
                .map(|p| c.project(p).map(|q| Detection::new(q.x, q.y, 1.0)))
                .collect()
        })
        .collect()
}

/// (mean, max) 3-D error in mm over the triangulated landmarks, and how many were missing.
fn error_mm(out: &Triangulation, truth: &[Vector3<f64>]) -> (f64, f64, usize) {
    let errs: Vec<f64> = out
        .landmarks
        .iter()
        .zip(truth)
        .filter_map(|(l, p)| l.point.map(|x| (x - p).norm() * 1e3))
        .collect();
    let mean = errs.iter().sum::<f64>() / errs.len().max(1) as f64;
    let max = errs.iter().copied().fold(0.0, f64::max);
    (mean, max, truth.len() - errs.len())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // The hand, tilted and held 1 m in front of the world origin.
    let pose = Rotation3::from_euler_angles(0.4, -0.3, 0.8);
    let wrist = Vector3::new(0.05, 1.0, 0.9);
    let hand: Vec<Vector3<f64>> = right_hand().iter().map(|p| pose * p + wrist).collect();
    let centre = hand.iter().sum::<Vector3<f64>>() / hand.len() as f64;

    // Four cameras about 0.6 m from the hand: front, both sides, above-behind.
    let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0)?;
    let size = Some(ImageSize {
        width: 640,
        height: 480,
    });
    let mut cams = CameraSet::new();
    for (name, dir) in [
        ("front", [0.0, -1.0, 0.2]),
        ("right", [1.0, 0.1, 0.3]),
        ("left", [-1.0, 0.2, 0.1]),
        ("top", [0.2, 0.5, 1.0]),
    ] {
        let eye = centre + Vector3::from(dir).normalize() * 0.6;
        cams.push(name, Camera::look_at(k, eye, centre, Vector3::z())?, size)?;
    }
    let mut tri = Triangulator::new(cams.cameras(), TriangulatorConfig::default())?;
    let mut out = Triangulation::with_capacity(hand.len());

    // 1. Exact detections.
    tri.triangulate_into(&detect(&cams, &hand), &mut out)?;
    let (mean, max, missing) = error_mm(&out, &hand);
    println!("exact views:      mean {mean:.2e} mm, max {max:.2e} mm, {missing} missing");

    // 2. 1-px Gaussian noise, 200 frames; DLT alone vs refined.
    let mut rng = Rng(42);
    let mut dlt = Triangulator::new(
        cams.cameras(),
        TriangulatorConfig {
            refine: false,
            ..Default::default()
        },
    )?;
    let (mut sum_dlt, mut sum_ref, mut worst) = (0.0, 0.0, 0.0f64);
    let frames = 200;
    for _ in 0..frames {
        let mut views = detect(&cams, &hand);
        for d in views.iter_mut().flatten().flatten() {
            d.u += rng.normal();
            d.v += rng.normal();
        }
        let (m, _, _) = error_mm(&dlt.triangulate(&views)?, &hand);
        sum_dlt += m;
        tri.triangulate_into(&views, &mut out)?;
        let (m, mx, _) = error_mm(&out, &hand);
        sum_ref += m;
        worst = worst.max(mx);
    }
    println!(
        "1-px noise:       mean {:.3} mm refined ({:.3} mm DLT alone), max {worst:.3} mm",
        sum_ref / frames as f64,
        sum_dlt / frames as f64
    );

    // 3. Camera "left" off by 80 px for every landmark (plus 1-px noise everywhere), against the
    //    three good cameras alone.
    let bad = cams.index_of("left").ok_or("no camera 'left'")?;
    let mut views = detect(&cams, &hand);
    for d in views.iter_mut().flatten().flatten() {
        d.u += rng.normal();
        d.v += rng.normal();
    }
    let mut three = views.clone();
    three[bad].iter_mut().for_each(|d| *d = None);
    for d in views[bad].iter_mut().flatten() {
        d.u += 80.0;
    }
    let (mean3, _, _) = error_mm(&tri.triangulate(&three)?, &hand);
    let mut naive = Triangulator::new(
        cams.cameras(),
        TriangulatorConfig {
            max_reprojection_error_px: f64::INFINITY,
            ..Default::default()
        },
    )?;
    let (mean_naive, _, _) = error_mm(&naive.triangulate(&views)?, &hand);
    tri.triangulate_into(&views, &mut out)?;
    let (mean, max, missing) = error_mm(&out, &hand);
    let used_bad = out
        .landmarks
        .iter()
        .filter(|l| l.views_used.contains(bad))
        .count();
    println!(
        "outlier view:     mean {mean:.3} mm, max {max:.3} mm, {missing} missing \
         (3 good views alone {mean3:.3} mm; without rejection {mean_naive:.1} mm)"
    );
    println!(
        "                  '{}' rejected for {} of {} landmarks (still used by {used_bad})",
        cams.names()[bad],
        out.rejected_views,
        hand.len()
    );
    let l = &out.landmarks[8];
    let names: Vec<&str> = l
        .views_used
        .iter()
        .map(|i| cams.names()[i].as_str())
        .collect();
    println!(
        "index tip:        views used {names:?}, RMS reprojection {:.2} px",
        l.rms_px.unwrap_or(f64::NAN)
    );
    Ok(())
}
