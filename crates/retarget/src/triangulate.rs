//! Multi-view triangulation: 2-D landmark detections from N calibrated cameras → 3-D landmarks.
//!
//! For every landmark independently (any landmark count; MediaPipe hands have 21):
//!
//! 1. **Gather** the usable detections: a view counts when its [`Detection`] is present, finite,
//!    has confidence in (0, 1] and at least [`TriangulatorConfig::min_confidence`]. A NaN or
//!    infinite pixel or confidence, or a confidence outside [0, 1], never reaches the solver; it
//!    is counted in [`Triangulation::invalid_detections`].
//! 2. **Linear DLT**, rows weighted by confidence (see *Conditioning* below).
//! 3. **Outlier rejection**: the per-view reprojection errors ‖π_i(X) − (uᵢ, vᵢ)‖ (pixels,
//!    unweighted) are computed, a view in which the point lies behind the camera counting as an
//!    infinite error. While the worst exceeds [`TriangulatorConfig::max_reprojection_error_px`]
//!    and more than two views remain, the worst view is dropped and the landmark re-solved.
//!    (With only three views, one of them wrong, two nearly opposite cameras can share the
//!    blame almost equally and the worst view may be a good one; four or more views make the
//!    choice reliable.)
//! 4. **Refinement** (optional, [`TriangulatorConfig::refine`]) of a view set whose DLT solution
//!    passes the threshold (or that is down to two views): a few Levenberg–Marquardt steps on the
//!    confidence-weighted pixel reprojection error Σᵢ cᵢ²‖π_i(X) − (uᵢ, vᵢ)‖². A step is only
//!    taken when it lowers that cost and keeps the point in front of every view, so refinement
//!    never makes the reprojection error worse than the DLT solution. The refined errors are
//!    checked against the threshold again (and rejection continues if one fails).
//! 5. A landmark is **missing** (never invented) when fewer than two views are usable, the
//!    remaining two views still disagree, the point lies behind one of them, or the geometry is
//!    degenerate (rays parallel): see [`LandmarkStatus`].
//!
//! ## Conditioning
//!
//! The DLT equations of view i, for normalised image coordinates (x, y) = K⁻¹·[u v 1] and
//! world→camera rows r₁, r₂, r₃, t, are
//!
//! ```text
//! fx/f̄ · (x r₃ − r₁)·X = fx/f̄ · (t₁ − x t₃),     fy/f̄ · (y r₃ − r₂)·X = fy/f̄ · (t₂ − y t₃)
//! ```
//!
//! with f̄ the mean focal length of the rig. Multiplied by f̄ these are exactly the pixel-space
//! rows u·P₃ − P₁ of P = K[R | t], but formed without the cancellation of large pixel products
//! (u·P₃ and P₁ are both ~ 10⁵ while their difference is ~ 10²); the fx/f̄ factors keep the
//! algebraic residual proportional to the pixel residual (divided by depth) when focal lengths
//! differ between cameras. On the world side, the triangulator works in a frame centred on the
//! mean camera centre and scaled by the RMS camera distance from it (a per-rig similarity,
//! computed once), so the unknowns and the translations are O(1). This is Hartley's
//! conditioning: for triangulation an isotropic per-view image normalisation only rescales each
//! view's rows, which normalised coordinates plus the fx/f̄ factor already do, and the world
//! similarity removes the badly scaled last column.
//!
//! The conditioned system is solved in its inhomogeneous 3 × 3 least-squares form (X̃ = [X 1],
//! normal equations by Cholesky). Because the conditioned rows are O(1) and well spread, the
//! normal matrix has a condition number of order 10–10³ for hand-sized rigs, so forming it
//! costs only a few digits. Measured (unit test `conditioning_matters`: 4 cameras ~0.6 m from a
//! hand-sized cloud, exact pixels, max error over 50 points) with the world origin at the rig /
//! 6 m / 59 m / 590 m away: 1.2e-16 / 9.2e-16 / 8.1e-15 / 6.4e-14 m here (the last is the f64
//! resolution of coordinates at 590 m), against 4.6e-16 / 2.1e-14 / 2.1e-11 / 2.0e-8 m for the
//! textbook unconditioned pixel DLT solved as the smallest eigenvector of the 4 × 4 AᵀA. A normal
//! matrix whose Cholesky pivots fall below 10⁻¹² of its largest diagonal entry is treated as
//! degenerate.
//!
//! ## Allocation
//!
//! [`Triangulator::new`] preallocates the per-view scratch; [`Triangulator::triangulate_into`]
//! allocates nothing once its output holds capacity for the frame's landmarks.
//!
//! ```
//! use nalgebra::Vector3;
//! use nestdex_retarget::camera::{Camera, Intrinsics};
//! use nestdex_retarget::triangulate::{Detection, Triangulator, TriangulatorConfig};
//!
//! let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0)?;
//! let eyes = [[0.6, 0.0, 0.1], [-0.6, 0.0, 0.1], [0.0, 0.6, 0.1], [0.0, -0.6, 0.1]];
//! let cams: Vec<Camera> = eyes
//!     .iter()
//!     .map(|e| Camera::look_at(k, Vector3::from(*e), Vector3::zeros(), Vector3::z()))
//!     .collect::<Result<_, _>>()?;
//! let point = Vector3::new(0.02, -0.01, 0.05);
//! // One landmark per view; view 3 did not see it.
//! let views: Vec<Vec<Option<Detection>>> = cams
//!     .iter()
//!     .enumerate()
//!     .map(|(i, c)| {
//!         let p = c.project(&point).filter(|_| i != 3);
//!         vec![p.map(|p| Detection::new(p.x, p.y, 1.0))]
//!     })
//!     .collect();
//! let mut tri = Triangulator::new(&cams, TriangulatorConfig::default())?;
//! let out = tri.triangulate(&views)?;
//! let lm = &out.landmarks[0];
//! assert!((lm.point.expect("triangulated") - point).norm() < 1e-12);
//! assert_eq!(lm.views_used.iter().collect::<Vec<_>>(), [0, 1, 2]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::camera::Camera;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The most cameras a [`Triangulator`] handles (the width of [`ViewMask`]).
pub const MAX_VIEWS: usize = 64;

/// Default outlier threshold on a view's reprojection error, pixels.
pub const DEFAULT_MAX_REPROJECTION_ERROR_PX: f64 = 10.0;

/// Default number of refinement iterations.
pub const DEFAULT_REFINE_ITERATIONS: usize = 5;

/// Refinement stops once a step is below this fraction of (1 + |X̃|) in the conditioned frame
/// (about a nanometre for a rig of 1 m scale, far below any detector's noise).
const REFINE_STEP_TOLERANCE: f64 = 1e-9;

/// Relative Cholesky pivot below which a normal matrix counts as singular.
const PIVOT_TOLERANCE: f64 = 1e-12;

/// Errors of the triangulator. Each names what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TriangulationError {
    /// Fewer than two cameras.
    #[error("triangulation needs at least 2 cameras, got {0}")]
    TooFewCameras(usize),
    /// More cameras than [`MAX_VIEWS`].
    #[error("triangulation supports at most {max} cameras, got {got}")]
    TooManyCameras {
        /// The number of cameras given.
        got: usize,
        /// [`MAX_VIEWS`].
        max: usize,
    },
    /// The frame does not hold one detection list per camera.
    #[error("detections: expected one list per camera ({expected}), got {got}")]
    ViewCount {
        /// The number of cameras.
        expected: usize,
        /// The number of lists given.
        got: usize,
    },
    /// A view's detection list differs in length from view 0's.
    #[error("detections of view {view}: expected {expected} landmarks (as in view 0), got {got}")]
    LandmarkCount {
        /// The view.
        view: usize,
        /// View 0's landmark count.
        expected: usize,
        /// This view's landmark count.
        got: usize,
    },
    /// An invalid configuration value.
    #[error("invalid triangulator config {name} = {value}: {reason}")]
    InvalidConfig {
        /// The field.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What it must satisfy.
        reason: &'static str,
    },
}

impl From<TriangulationError> for nestdex_core::Error {
    fn from(e: TriangulationError) -> Self {
        match e {
            TriangulationError::ViewCount { expected, got } => {
                nestdex_core::Error::len_mismatch("detections (views)", expected, got)
            }
            TriangulationError::LandmarkCount {
                view,
                expected,
                got,
            } => nestdex_core::Error::len_mismatch(
                format!("detections of view {view} (landmarks)"),
                expected,
                got,
            ),
            other => nestdex_core::Error::Config(other.to_string()),
        }
    }
}

/// `Result` with [`TriangulationError`].
pub type Result<T, E = TriangulationError> = std::result::Result<T, E>;

/// One 2-D landmark detection: pixel (u, v) in the undistorted image and a confidence in [0, 1]
/// (0 = not detected).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Pixel column.
    pub u: f64,
    /// Pixel row.
    pub v: f64,
    /// Confidence in [0, 1]; 0 means missing.
    pub confidence: f64,
}

impl Detection {
    /// A detection.
    pub fn new(u: f64, v: f64, confidence: f64) -> Self {
        Detection { u, v, confidence }
    }
}

/// A set of view indices (bit i = view i), for up to [`MAX_VIEWS`] views.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ViewMask(u64);

impl ViewMask {
    /// No views.
    pub const EMPTY: ViewMask = ViewMask(0);

    /// A mask from its bits.
    pub fn from_bits(bits: u64) -> Self {
        ViewMask(bits)
    }

    /// The bits (bit i = view i).
    pub fn bits(self) -> u64 {
        self.0
    }

    /// True when view `view` is in the set (false for `view` ≥ 64).
    pub fn contains(self, view: usize) -> bool {
        view < MAX_VIEWS && self.0 & (1 << view) != 0
    }

    /// Adds a view (ignored for `view` ≥ 64).
    pub fn insert(&mut self, view: usize) {
        if view < MAX_VIEWS {
            self.0 |= 1 << view;
        }
    }

    /// Removes a view.
    pub fn remove(&mut self, view: usize) {
        if view < MAX_VIEWS {
            self.0 &= !(1 << view);
        }
    }

    /// Number of views in the set.
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }

    /// True when the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The views in increasing order.
    pub fn iter(self) -> impl Iterator<Item = usize> {
        let mut bits = self.0;
        std::iter::from_fn(move || {
            (bits != 0).then(|| {
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                i
            })
        })
    }
}

/// Why a landmark was (or was not) triangulated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LandmarkStatus {
    /// Triangulated; every used view reprojects within the threshold.
    Triangulated,
    /// Fewer than two usable views.
    TooFewViews,
    /// The last two views still disagree by more than the threshold.
    Inconsistent,
    /// With two views left, the point lies behind one of the cameras.
    BehindCamera,
    /// The rays are (nearly) parallel: depth cannot be resolved.
    Degenerate,
}

/// The result for one landmark.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangulatedLandmark {
    /// The point in world coordinates; `Some` exactly when `status` is
    /// [`LandmarkStatus::Triangulated`].
    pub point: Option<Vector3<f64>>,
    /// Why.
    pub status: LandmarkStatus,
    /// Views with a usable detection (before outlier rejection).
    pub views_detected: ViewMask,
    /// Views used in the final solution (empty when the landmark is missing); views in
    /// `views_detected` but not here were rejected as outliers.
    pub views_used: ViewMask,
    /// RMS over the used views of the pixel reprojection error, √(Σᵢ‖eᵢ‖² / n); `None` when the
    /// landmark is missing.
    pub rms_px: Option<f64>,
}

impl TriangulatedLandmark {
    fn missing(status: LandmarkStatus, views_detected: ViewMask) -> Self {
        TriangulatedLandmark {
            point: None,
            status,
            views_detected,
            views_used: ViewMask::EMPTY,
            rms_px: None,
        }
    }
}

/// The result for one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Triangulation {
    /// One entry per landmark, in input order.
    pub landmarks: Vec<TriangulatedLandmark>,
    /// Detections dropped because u, v or confidence was NaN/infinite or the confidence was
    /// outside [0, 1].
    pub invalid_detections: usize,
    /// Views dropped by outlier rejection, summed over landmarks.
    pub rejected_views: usize,
}

impl Triangulation {
    /// An empty result with room for `landmarks` landmarks.
    pub fn with_capacity(landmarks: usize) -> Self {
        Triangulation {
            landmarks: Vec::with_capacity(landmarks),
            invalid_detections: 0,
            rejected_views: 0,
        }
    }

    /// Number of landmarks triangulated.
    pub fn triangulated_count(&self) -> usize {
        self.landmarks.iter().filter(|l| l.point.is_some()).count()
    }

    /// The points, `None` for missing landmarks.
    pub fn points(&self) -> impl Iterator<Item = Option<Vector3<f64>>> + '_ {
        self.landmarks.iter().map(|l| l.point)
    }
}

/// Triangulator settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TriangulatorConfig {
    /// Outlier threshold on a view's reprojection error, pixels (> 0; `f64::INFINITY` disables
    /// rejection). Default [`DEFAULT_MAX_REPROJECTION_ERROR_PX`].
    pub max_reprojection_error_px: f64,
    /// Detections with a lower confidence are ignored, in [0, 1]; confidence 0 is always
    /// ignored. Default 0.
    pub min_confidence: f64,
    /// Refine the DLT solution on the pixel reprojection error. Default true.
    pub refine: bool,
    /// Most Levenberg–Marquardt iterations per solve. Default [`DEFAULT_REFINE_ITERATIONS`].
    pub refine_iterations: usize,
}

impl Default for TriangulatorConfig {
    fn default() -> Self {
        TriangulatorConfig {
            max_reprojection_error_px: DEFAULT_MAX_REPROJECTION_ERROR_PX,
            min_confidence: 0.0,
            refine: true,
            refine_iterations: DEFAULT_REFINE_ITERATIONS,
        }
    }
}

impl TriangulatorConfig {
    /// Checks the threshold (> 0, not NaN) and `min_confidence` (in [0, 1]).
    pub fn validate(&self) -> Result<()> {
        let t = self.max_reprojection_error_px;
        if t.is_nan() || t <= 0.0 {
            return Err(TriangulationError::InvalidConfig {
                name: "max_reprojection_error_px",
                value: t,
                reason: "must be > 0",
            });
        }
        let c = self.min_confidence;
        if !(0.0..=1.0).contains(&c) {
            return Err(TriangulationError::InvalidConfig {
                name: "min_confidence",
                value: c,
                reason: "must be in [0, 1]",
            });
        }
        Ok(())
    }
}

/// A camera in the conditioned world frame.
#[derive(Clone, Copy, Debug)]
struct View {
    /// Rows of R.
    r: [Vector3<f64>; 3],
    /// (R·c + t) / s.
    t: Vector3<f64>,
    fx: f64,
    fy: f64,
    /// fx / f̄, fy / f̄.
    sx: f64,
    sy: f64,
}

impl View {
    /// Camera coordinates (in conditioned units) of a conditioned point.
    fn cam_coords(&self, x: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            self.r[0].dot(x) + self.t.x,
            self.r[1].dot(x) + self.t.y,
            self.r[2].dot(x) + self.t.z,
        )
    }
}

/// A usable detection in the scratch list.
#[derive(Clone, Copy, Debug)]
struct Obs {
    view: usize,
    /// Normalised image coordinates.
    x: f64,
    y: f64,
    /// Confidence weight.
    w: f64,
}

/// Multi-view triangulator for a fixed camera rig, with preallocated scratch.
#[derive(Clone, Debug)]
pub struct Triangulator {
    cameras: Vec<Camera>,
    views: Vec<View>,
    /// Conditioning similarity: X = scale · X̃ + centre.
    centre: Vector3<f64>,
    scale: f64,
    config: TriangulatorConfig,
    obs: Vec<Obs>,
}

impl Triangulator {
    /// A triangulator for `cameras` (view i = `cameras[i]`; 2 to [`MAX_VIEWS`] cameras).
    pub fn new(cameras: &[Camera], config: TriangulatorConfig) -> Result<Self> {
        config.validate()?;
        let n = cameras.len();
        if n < 2 {
            return Err(TriangulationError::TooFewCameras(n));
        }
        if n > MAX_VIEWS {
            return Err(TriangulationError::TooManyCameras {
                got: n,
                max: MAX_VIEWS,
            });
        }
        let centres: Vec<Vector3<f64>> = cameras.iter().map(Camera::centre).collect();
        let centre = centres.iter().sum::<Vector3<f64>>() / n as f64;
        let ms = centres
            .iter()
            .map(|c| (c - centre).norm_squared())
            .sum::<f64>()
            / n as f64;
        let mut scale = ms.sqrt();
        if !exceeds(scale, 1e-12 * (1.0 + centre.norm())) {
            scale = 1.0;
        }
        let f_ref = cameras
            .iter()
            .map(|c| (c.intrinsics().fx * c.intrinsics().fy).sqrt())
            .sum::<f64>()
            / n as f64;
        let views = cameras
            .iter()
            .map(|c| {
                let r = c.rotation();
                let k = c.intrinsics();
                View {
                    r: [0, 1, 2].map(|i| r.row(i).transpose()),
                    t: (r * centre + c.translation()) / scale,
                    fx: k.fx,
                    fy: k.fy,
                    sx: k.fx / f_ref,
                    sy: k.fy / f_ref,
                }
            })
            .collect();
        Ok(Triangulator {
            cameras: cameras.to_vec(),
            views,
            centre,
            scale,
            config,
            obs: Vec::with_capacity(n),
        })
    }

    /// The cameras, in view order.
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// Number of views (cameras).
    pub fn view_count(&self) -> usize {
        self.cameras.len()
    }

    /// The settings.
    pub fn config(&self) -> &TriangulatorConfig {
        &self.config
    }

    /// Replaces the settings (validated first).
    pub fn set_config(&mut self, config: TriangulatorConfig) -> Result<()> {
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// Triangulates one frame: `views[i][l]` is landmark l's detection in camera i (`None` when
    /// not detected). Every view must list the same number of landmarks.
    pub fn triangulate<V: AsRef<[Option<Detection>]>>(
        &mut self,
        views: &[V],
    ) -> Result<Triangulation> {
        let mut out = Triangulation::default();
        self.triangulate_into(views, &mut out)?;
        Ok(out)
    }

    /// As [`Triangulator::triangulate`], writing into `out` (its landmarks are replaced and its
    /// counters reset). Allocates nothing when `out.landmarks` already has the capacity.
    pub fn triangulate_into<V: AsRef<[Option<Detection>]>>(
        &mut self,
        views: &[V],
        out: &mut Triangulation,
    ) -> Result<()> {
        let n = self.views.len();
        if views.len() != n {
            return Err(TriangulationError::ViewCount {
                expected: n,
                got: views.len(),
            });
        }
        let count = views[0].as_ref().len();
        for (view, v) in views.iter().enumerate() {
            let got = v.as_ref().len();
            if got != count {
                return Err(TriangulationError::LandmarkCount {
                    view,
                    expected: count,
                    got,
                });
            }
        }
        out.landmarks.clear();
        out.landmarks.reserve(count);
        out.invalid_detections = 0;
        out.rejected_views = 0;
        for l in 0..count {
            let lm = self.solve(
                |i| views[i].as_ref()[l],
                &mut out.invalid_detections,
                &mut out.rejected_views,
            );
            out.landmarks.push(lm);
        }
        Ok(())
    }

    /// Triangulates a single landmark from its detection in each view (`detections[i]` for
    /// camera i). Invalid detections are ignored (they are absent from `views_detected`).
    pub fn triangulate_point(
        &mut self,
        detections: &[Option<Detection>],
    ) -> Result<TriangulatedLandmark> {
        if detections.len() != self.views.len() {
            return Err(TriangulationError::ViewCount {
                expected: self.views.len(),
                got: detections.len(),
            });
        }
        let (mut invalid, mut rejected) = (0, 0);
        Ok(self.solve(|i| detections[i], &mut invalid, &mut rejected))
    }

    fn solve(
        &mut self,
        detection: impl Fn(usize) -> Option<Detection>,
        invalid: &mut usize,
        rejected: &mut usize,
    ) -> TriangulatedLandmark {
        let cfg = self.config;
        let obs = &mut self.obs;
        let views = &self.views;
        obs.clear();
        let mut detected = ViewMask::EMPTY;
        for (i, cam) in self.cameras.iter().enumerate() {
            let Some(d) = detection(i) else { continue };
            let finite = d.u.is_finite() && d.v.is_finite() && d.confidence.is_finite();
            if !finite || !(0.0..=1.0).contains(&d.confidence) {
                *invalid += 1;
                continue;
            }
            if d.confidence == 0.0 || d.confidence < cfg.min_confidence {
                continue;
            }
            let (x, y) = cam.intrinsics().normalize(d.u, d.v);
            obs.push(Obs {
                view: i,
                x,
                y,
                w: d.confidence,
            });
            detected.insert(i);
        }
        loop {
            let n = obs.len();
            if n < 2 {
                return TriangulatedLandmark::missing(LandmarkStatus::TooFewViews, detected);
            }
            let Some(mut x) = dlt(views, obs) else {
                return TriangulatedLandmark::missing(LandmarkStatus::Degenerate, detected);
            };
            let (mut worst, mut worst_err, mut sum_sq) = view_errors(views, obs, &x);
            // While more than two views remain, a DLT solution that already fails the threshold
            // drops its worst view without being refined; refinement runs on candidate sets.
            let reject_now = n > 2 && worst_err > cfg.max_reprojection_error_px;
            if cfg.refine && !reject_now {
                x = refine(views, obs, x, cfg.refine_iterations);
                (worst, worst_err, sum_sq) = view_errors(views, obs, &x);
            }
            if worst_err <= cfg.max_reprojection_error_px {
                let mut used = ViewMask::EMPTY;
                for o in obs.iter() {
                    used.insert(o.view);
                }
                return TriangulatedLandmark {
                    point: Some(x * self.scale + self.centre),
                    status: LandmarkStatus::Triangulated,
                    views_detected: detected,
                    views_used: used,
                    rms_px: Some((sum_sq / n as f64).sqrt()),
                };
            }
            if n > 2 {
                obs.swap_remove(worst);
                *rejected += 1;
                continue;
            }
            let status = if worst_err == f64::INFINITY {
                LandmarkStatus::BehindCamera
            } else {
                LandmarkStatus::Inconsistent
            };
            return TriangulatedLandmark::missing(status, detected);
        }
    }
}

/// `value > bound`, false when `value` is NaN.
#[inline]
fn exceeds(value: f64, bound: f64) -> bool {
    value > bound
}

/// (index of the worst view, its error, sum of squared errors) over the observations, pixels.
fn view_errors(views: &[View], obs: &[Obs], x: &Vector3<f64>) -> (usize, f64, f64) {
    let (mut worst, mut worst_err, mut sum_sq) = (0, 0.0f64, 0.0);
    for (k, o) in obs.iter().enumerate() {
        let e = reprojection_error(&views[o.view], o, x);
        sum_sq += e * e;
        if e > worst_err || k == 0 {
            worst = k;
            worst_err = e;
        }
    }
    (worst, worst_err, sum_sq)
}

/// Pixel reprojection error of a conditioned point in one view; ∞ when the point is not in
/// front of the camera (or the result is not finite).
fn reprojection_error(view: &View, o: &Obs, x: &Vector3<f64>) -> f64 {
    let c = view.cam_coords(x);
    if !exceeds(c.z, 0.0) {
        return f64::INFINITY;
    }
    let du = view.fx * (c.x / c.z - o.x);
    let dv = view.fy * (c.y / c.z - o.y);
    let e = (du * du + dv * dv).sqrt();
    if e.is_finite() { e } else { f64::INFINITY }
}

/// Solves M·x = b for a symmetric positive definite 3 × 3 M by Cholesky; `None` when a pivot
/// falls below [`PIVOT_TOLERANCE`] of the largest diagonal entry (or anything is not finite).
fn solve_spd3(m: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let scale = m[(0, 0)].max(m[(1, 1)]).max(m[(2, 2)]);
    if !exceeds(scale, 0.0) || !scale.is_finite() {
        return None;
    }
    let tol = scale * PIVOT_TOLERANCE;
    let d0 = m[(0, 0)];
    if !exceeds(d0, tol) {
        return None;
    }
    let l00 = d0.sqrt();
    let l10 = m[(1, 0)] / l00;
    let l20 = m[(2, 0)] / l00;
    let d1 = m[(1, 1)] - l10 * l10;
    if !exceeds(d1, tol) {
        return None;
    }
    let l11 = d1.sqrt();
    let l21 = (m[(2, 1)] - l20 * l10) / l11;
    let d2 = m[(2, 2)] - l20 * l20 - l21 * l21;
    if !exceeds(d2, tol) {
        return None;
    }
    let l22 = d2.sqrt();
    // L·y = b, then Lᵀ·x = y.
    let y0 = b.x / l00;
    let y1 = (b.y - l10 * y0) / l11;
    let y2 = (b.z - l20 * y0 - l21 * y1) / l22;
    let x2 = y2 / l22;
    let x1 = (y1 - l21 * x2) / l11;
    let x0 = (y0 - l10 * x1 - l20 * x2) / l00;
    let x = Vector3::new(x0, x1, x2);
    (x.x.is_finite() && x.y.is_finite() && x.z.is_finite()).then_some(x)
}

/// Adds a·aᵀ (lower triangle and diagonal only) and a·r to the normal equations.
#[inline]
fn accumulate(m: &mut Matrix3<f64>, g: &mut Vector3<f64>, a: &Vector3<f64>, r: f64) {
    for j in 0..3 {
        for i in j..3 {
            m[(i, j)] += a[i] * a[j];
        }
    }
    *g += a * r;
}

/// Fills the upper triangle from the lower one.
#[inline]
fn symmetrize(m: &mut Matrix3<f64>) {
    m[(0, 1)] = m[(1, 0)];
    m[(0, 2)] = m[(2, 0)];
    m[(1, 2)] = m[(2, 1)];
}

/// Confidence-weighted inhomogeneous DLT in the conditioned frame.
fn dlt(views: &[View], obs: &[Obs]) -> Option<Vector3<f64>> {
    let mut m = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for o in obs {
        let v = &views[o.view];
        let wu = o.w * v.sx;
        let wv = o.w * v.sy;
        let au = (v.r[2] * o.x - v.r[0]) * wu;
        let av = (v.r[2] * o.y - v.r[1]) * wv;
        accumulate(&mut m, &mut b, &au, (v.t.x - o.x * v.t.z) * wu);
        accumulate(&mut m, &mut b, &av, (v.t.y - o.y * v.t.z) * wv);
    }
    symmetrize(&mut m);
    solve_spd3(&m, &b)
}

/// Weighted pixel cost, Gauss–Newton matrix JᵀJ and gradient Jᵀr at a conditioned point;
/// `None` when the point is not in front of every view.
fn linearise(
    views: &[View],
    obs: &[Obs],
    x: &Vector3<f64>,
) -> Option<(f64, Matrix3<f64>, Vector3<f64>)> {
    let mut cost = 0.0;
    let mut h = Matrix3::zeros();
    let mut g = Vector3::zeros();
    for o in obs {
        let v = &views[o.view];
        let c = v.cam_coords(x);
        if !exceeds(c.z, 0.0) {
            return None;
        }
        let iz = 1.0 / c.z;
        let (xn, yn) = (c.x * iz, c.y * iz);
        let ru = o.w * v.fx * (xn - o.x);
        let rv = o.w * v.fy * (yn - o.y);
        cost += ru * ru + rv * rv;
        let ju = (v.r[0] - v.r[2] * xn) * (o.w * v.fx * iz);
        let jv = (v.r[1] - v.r[2] * yn) * (o.w * v.fy * iz);
        accumulate(&mut h, &mut g, &ju, ru);
        accumulate(&mut h, &mut g, &jv, rv);
    }
    symmetrize(&mut h);
    cost.is_finite().then_some((cost, h, g))
}

/// Levenberg–Marquardt on the weighted pixel reprojection error, starting at `x`; only steps
/// that lower the cost (and keep the point in front of every view) are taken.
fn refine(views: &[View], obs: &[Obs], mut x: Vector3<f64>, iterations: usize) -> Vector3<f64> {
    let Some((mut cost, mut h, mut g)) = linearise(views, obs, &x) else {
        return x;
    };
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        if cost == 0.0 {
            break;
        }
        let mut a = h;
        for i in 0..3 {
            a[(i, i)] *= 1.0 + lambda;
        }
        let Some(step) = solve_spd3(&a, &-g) else {
            break;
        };
        // Converged: the step is negligible (about a nanometre at rig scale).
        if step.norm() <= REFINE_STEP_TOLERANCE * (1.0 + x.norm()) {
            break;
        }
        let candidate = x + step;
        match linearise(views, obs, &candidate) {
            Some((c, h2, g2)) if c < cost => {
                x = candidate;
                (cost, h, g) = (c, h2, g2);
                lambda = (lambda * 0.1).max(1e-9);
            }
            _ => {
                lambda *= 10.0;
                if lambda > 1e6 {
                    break;
                }
            }
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    fn rig(offset: Vector3<f64>) -> Vec<Camera> {
        let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0).unwrap();
        [
            [0.6, 0.0, 0.15],
            [-0.45, 0.4, 0.2],
            [0.05, -0.6, 0.1],
            [0.1, 0.3, 0.55],
        ]
        .iter()
        .map(|e| Camera::look_at(k, Vector3::from(*e) + offset, offset, Vector3::z()).unwrap())
        .collect()
    }

    /// Textbook pixel-space DLT: 4 × 4 AᵀA from rows u·P₃ − P₁, smallest eigenvector.
    fn naive_dlt(cams: &[Camera], px: &[(f64, f64)]) -> Vector3<f64> {
        let mut ata = nalgebra::Matrix4::<f64>::zeros();
        for (c, &(u, v)) in cams.iter().zip(px) {
            let p = c.projection_matrix();
            for row in [p.row(2) * u - p.row(0), p.row(2) * v - p.row(1)] {
                ata += row.transpose() * row;
            }
        }
        let eig = ata.symmetric_eigen();
        let i = eig.eigenvalues.imin();
        let h = eig.eigenvectors.column(i);
        Vector3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3])
    }

    #[test]
    fn conditioning_matters() {
        // Same rig near the origin and 5 m away from it; exact pixels.
        for offset in [
            Vector3::zeros(),
            Vector3::new(5.0, -3.0, 1.0),
            Vector3::new(50.0, -30.0, 10.0),
            Vector3::new(500.0, -300.0, 100.0),
        ] {
            let cams = rig(offset);
            let mut tri = Triangulator::new(&cams, TriangulatorConfig::default()).unwrap();
            let (mut ours, mut naive) = (0.0f64, 0.0f64);
            for i in 0..50 {
                let t = i as f64 * 0.37;
                let p =
                    offset + Vector3::new(0.08 * t.sin(), 0.07 * t.cos(), 0.05 * (2.0 * t).sin());
                let px: Vec<(f64, f64)> = cams
                    .iter()
                    .map(|c| c.project(&p).map(|q| (q.x, q.y)).unwrap())
                    .collect();
                let dets: Vec<_> = px
                    .iter()
                    .map(|&(u, v)| Some(Detection::new(u, v, 1.0)))
                    .collect();
                tri.config.refine = false;
                let lm = tri.triangulate_point(&dets).unwrap();
                ours = ours.max((lm.point.unwrap() - p).norm());
                naive = naive.max((naive_dlt(&cams, &px) - p).norm());
            }
            println!(
                "rig offset {:.1} m: conditioned 3x3 DLT max error {ours:.2e} m, naive pixel 4x4 AᵀA {naive:.2e} m",
                offset.norm()
            );
            assert!(ours < 1e-12 * (1.0 + offset.norm()), "{ours}");
        }
    }

    #[test]
    fn spd_solver_rejects_singular() {
        let m = Matrix3::new(1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(solve_spd3(&m, &Vector3::zeros()).is_none());
        let m = Matrix3::new(4.0, 2.0, 0.0, 2.0, 3.0, 1.0, 0.0, 1.0, 2.0);
        let b = Vector3::new(1.0, 2.0, 3.0);
        let x = solve_spd3(&m, &b).unwrap();
        assert!((m * x - b).norm() < 1e-14);
    }

    #[test]
    fn view_mask() {
        let mut m = ViewMask::EMPTY;
        m.insert(0);
        m.insert(5);
        m.insert(63);
        m.insert(64);
        assert_eq!(m.iter().collect::<Vec<_>>(), [0, 5, 63]);
        assert_eq!(m.len(), 3);
        m.remove(5);
        assert!(!m.contains(5) && m.contains(63) && !m.contains(99));
    }

    #[test]
    fn config_validation_names_field() {
        let cams = rig(Vector3::zeros());
        let cfg = TriangulatorConfig {
            min_confidence: 1.5,
            ..Default::default()
        };
        let e = Triangulator::new(&cams, cfg).unwrap_err().to_string();
        assert_eq!(
            e,
            "invalid triangulator config min_confidence = 1.5: must be in [0, 1]"
        );
        let e = Triangulator::new(&cams[..1], TriangulatorConfig::default()).unwrap_err();
        assert_eq!(e, TriangulationError::TooFewCameras(1));
        let cfg: TriangulatorConfig =
            serde_json::from_str(r#"{"max_reprojection_error_px": 4.0}"#).unwrap();
        assert_eq!(cfg.max_reprojection_error_px, 4.0);
        assert!(cfg.refine);
    }
}
