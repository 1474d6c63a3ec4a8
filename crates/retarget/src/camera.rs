//! Calibrated pinhole cameras and named camera sets loaded from JSON or YAML.
//!
//! ## Model
//!
//! A [`Camera`] is an ideal pinhole: intrinsics fx, fy (focal lengths in pixels), cx, cy
//! (principal point in pixels), no skew, and **no lens distortion** — detections must come from
//! images that were already undistorted (or from a detector run on undistorted images). The
//! extrinsics map world to camera coordinates,
//!
//! ```text
//! x_cam = R · X + t,     u = fx · x_cam.x / x_cam.z + cx,     v = fy · x_cam.y / x_cam.z + cy,
//! ```
//!
//! with the OpenCV axis convention: x right, y down, z forward (along the optical axis). R must be
//! a rotation (orthonormal with determinant +1, within [`ROTATION_TOLERANCE`]). A camera can also
//! be made from its pose in the world ([`Camera::from_pose`]) or by aiming it
//! ([`Camera::look_at`]).
//!
//! ```
//! use nalgebra::Vector3;
//! use nestdex_retarget::camera::{Camera, Intrinsics};
//!
//! let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0)?;
//! let cam = Camera::look_at(k, Vector3::new(0.0, -0.6, 0.0), Vector3::zeros(), Vector3::z())?;
//! // The target lands on the principal point; a point behind the camera does not project.
//! let p = cam.project(&Vector3::zeros()).expect("in front");
//! assert!((p.x - 320.0).abs() < 1e-12 && (p.y - 240.0).abs() < 1e-12);
//! assert!(cam.project(&Vector3::new(0.0, -1.0, 0.0)).is_none());
//! # Ok::<(), nestdex_retarget::camera::CameraError>(())
//! ```
//!
//! ## Camera files
//!
//! [`CameraSet::load`] reads a `.json`, `.yaml` or `.yml` file (chosen by extension) holding an
//! ordered list of named cameras; the order is the view index used by the triangulator. In YAML:
//!
//! ```yaml
//! cameras:
//!   - name: front                  # unique, non-empty
//!     width: 1280                  # optional image size in pixels (both or neither)
//!     height: 720
//!     intrinsics: { fx: 910.2, fy: 909.8, cx: 641.3, cy: 362.0 }
//!     extrinsics:
//!       convention: world_to_camera  # optional, the default: x_cam = R·X + t
//!       rotation: [[1, 0, 0], [0, 0, -1], [0, 1, 0]]   # rows of R
//!       translation: [0.0, 0.0, 0.6]                   # t, metres
//!   - name: left
//!     intrinsics: { fx: 600, fy: 600, cx: 320, cy: 240 }
//!     extrinsics:
//!       convention: camera_to_world  # the camera's pose: rotation = camera axes in the world,
//!       rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  #   translation = camera centre
//!       translation: [-0.6, 0.0, 0.0]
//! ```
//!
//! The JSON layout is the same (`{"cameras": [{"name": "front", "intrinsics": {...}, ...}]}`).
//! Unknown keys are rejected. Every error names the file and, where it can be told, the camera
//! and the field: `cams.yaml: camera 'left': rotation is not orthonormal …`,
//! `cams.json: camera 'front': unknown variant `sideways`, expected `world_to_camera` or
//! `camera_to_world` at line 7 column 33`. [`CameraSet::save`] writes either format (always in
//! the `world_to_camera` convention).

use nalgebra::{Matrix3, Matrix3x4, Point2, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// Largest accepted deviation of a rotation from orthonormality (max |RᵀR − I| entry) and of its
/// determinant from +1.
pub const ROTATION_TOLERANCE: f64 = 1e-6;

/// Errors of the camera model and of camera files. Each names what was wrong; file errors name
/// the file and, where known, the camera.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// A numeric parameter outside its valid range (or not finite).
    #[error("{field} = {value} is invalid: {reason}")]
    InvalidValue {
        /// The parameter's name ("fx", "translation", "width", …).
        field: &'static str,
        /// The offending value.
        value: f64,
        /// What the value must satisfy.
        reason: &'static str,
    },
    /// The rotation matrix is not orthonormal with determinant +1.
    #[error(
        "rotation is not orthonormal with determinant +1: max |RᵀR − I| = {orthonormality_error:.3e}, det = {determinant} (tolerance {tolerance:e})"
    )]
    NotARotation {
        /// Largest entry of |RᵀR − I|.
        orthonormality_error: f64,
        /// det R.
        determinant: f64,
        /// The tolerance applied ([`ROTATION_TOLERANCE`]).
        tolerance: f64,
    },
    /// `look_at` cannot define the camera axes.
    #[error("look_at: {0}")]
    DegenerateLookAt(&'static str),
    /// Only one of the image width and height was given.
    #[error("image size needs both width and height (only {given} was given)")]
    PartialImageSize {
        /// The field that was given ("width" or "height").
        given: &'static str,
    },
    /// A camera name that is empty.
    #[error("camera name must not be empty")]
    EmptyName,
    /// Two cameras with the same name.
    #[error("duplicate camera name '{0}'")]
    DuplicateName(String),
    /// An error about one named camera.
    #[error("camera '{camera}': {source}")]
    Camera {
        /// The camera's name.
        camera: String,
        /// What was wrong with it.
        #[source]
        source: Box<CameraError>,
    },
    /// A camera file (or text) that does not parse.
    #[error("{origin}: {}{message}", camera_prefix(.camera))]
    Parse {
        /// The file (or `<json text>` / `<yaml text>`).
        origin: String,
        /// The camera entry that fails, when it can be told (its name, or "#index").
        camera: Option<String>,
        /// The parser's message (with line and column where the parser gives them).
        message: String,
    },
    /// A camera file that parses but describes an invalid camera set.
    #[error("{origin}: {source}")]
    File {
        /// The file (or `<json text>` / `<yaml text>`).
        origin: String,
        /// What was wrong.
        #[source]
        source: Box<CameraError>,
    },
    /// A file name whose extension is not .json, .yaml or .yml.
    #[error("{}: unsupported camera file extension (expected .json, .yaml or .yml)", .path.display())]
    UnknownExtension {
        /// The file.
        path: PathBuf,
    },
    /// A camera file that cannot be read.
    #[error("cannot read camera file {}: {source}", .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A camera file that cannot be written.
    #[error("cannot write camera file {}: {source}", .path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The camera set could not be serialised.
    #[error("cannot serialise cameras as {format}: {message}")]
    Serialize {
        /// The format ("JSON" or "YAML").
        format: &'static str,
        /// The serialiser's message.
        message: String,
    },
}

fn camera_prefix(camera: &Option<String>) -> String {
    match camera {
        Some(name) => format!("camera '{name}': "),
        None => String::new(),
    }
}

impl From<CameraError> for nestdex_core::Error {
    fn from(e: CameraError) -> Self {
        match e {
            CameraError::Read { ref path, .. } | CameraError::Write { ref path, .. } => {
                let context = format!("camera file {}", path.display());
                nestdex_core::Error::backend(context, e)
            }
            other => nestdex_core::Error::Config(other.to_string()),
        }
    }
}

/// `Result` with [`CameraError`].
pub type Result<T, E = CameraError> = std::result::Result<T, E>;

fn check_positive(field: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(CameraError::InvalidValue {
            field,
            value,
            reason: "must be finite and > 0",
        })
    }
}

fn check_finite(field: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().find(|v| !v.is_finite()) {
        None => Ok(()),
        Some(&value) => Err(CameraError::InvalidValue {
            field,
            value,
            reason: "must be finite",
        }),
    }
}

/// Checks that `r` is orthonormal with determinant +1 within [`ROTATION_TOLERANCE`].
pub fn validate_rotation(r: &Matrix3<f64>) -> Result<()> {
    check_finite("rotation", r.as_slice())?;
    let dev = (r.transpose() * r - Matrix3::identity()).amax();
    let det = r.determinant();
    if dev <= ROTATION_TOLERANCE && (det - 1.0).abs() <= ROTATION_TOLERANCE {
        Ok(())
    } else {
        Err(CameraError::NotARotation {
            orthonormality_error: dev,
            determinant: det,
            tolerance: ROTATION_TOLERANCE,
        })
    }
}

/// Pinhole intrinsics in pixels (no skew, no distortion: images are assumed undistorted).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// Validated intrinsics: fx, fy finite and > 0, cx, cy finite.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self> {
        let k = Intrinsics { fx, fy, cx, cy };
        k.validate()?;
        Ok(k)
    }

    /// Checks fx, fy finite and > 0, cx, cy finite.
    pub fn validate(&self) -> Result<()> {
        check_positive("fx", self.fx)?;
        check_positive("fy", self.fy)?;
        check_finite("cx", &[self.cx])?;
        check_finite("cy", &[self.cy])
    }

    /// The 3×3 calibration matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Pixel (u, v) to normalised image coordinates K⁻¹·[u v 1] = ((u − cx)/fx, (v − cy)/fy).
    pub fn normalize(&self, u: f64, v: f64) -> (f64, f64) {
        ((u - self.cx) / self.fx, (v - self.cy) / self.fy)
    }

    /// Normalised image coordinates back to pixels.
    pub fn denormalize(&self, x: f64, y: f64) -> (f64, f64) {
        (self.fx * x + self.cx, self.fy * y + self.cy)
    }
}

/// A calibrated, undistorted pinhole camera: x_cam = R·X + t, then [`Intrinsics`].
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    intrinsics: Intrinsics,
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
}

impl Camera {
    /// A camera from intrinsics and the world→camera transform (x_cam = R·X + t). Fails when R
    /// is not a rotation (within [`ROTATION_TOLERANCE`]) or a value is not finite.
    pub fn new(
        intrinsics: Intrinsics,
        rotation: Matrix3<f64>,
        translation: Vector3<f64>,
    ) -> Result<Self> {
        intrinsics.validate()?;
        validate_rotation(&rotation)?;
        check_finite("translation", translation.as_slice())?;
        Ok(Camera {
            intrinsics,
            rotation,
            translation,
        })
    }

    /// A camera from its pose in the world: `camera_to_world` has the camera axes (x right,
    /// y down, z forward) as columns in world coordinates, and `centre` is the optical centre.
    pub fn from_pose(
        intrinsics: Intrinsics,
        camera_to_world: Matrix3<f64>,
        centre: Vector3<f64>,
    ) -> Result<Self> {
        validate_rotation(&camera_to_world)?;
        check_finite("camera centre", centre.as_slice())?;
        let r = camera_to_world.transpose();
        let t = -(r * centre);
        Camera::new(intrinsics, r, t)
    }

    /// A camera at `eye` looking at `target`, with image "up" (−y) as close to `up` as possible.
    /// Fails when eye = target or `up` is parallel to the viewing direction.
    pub fn look_at(
        intrinsics: Intrinsics,
        eye: Vector3<f64>,
        target: Vector3<f64>,
        up: Vector3<f64>,
    ) -> Result<Self> {
        check_finite("eye", eye.as_slice())?;
        check_finite("target", target.as_slice())?;
        check_finite("up", up.as_slice())?;
        let forward = target - eye;
        let fnorm = forward.norm();
        if fnorm <= f64::EPSILON * (1.0 + eye.norm().max(target.norm())) {
            return Err(CameraError::DegenerateLookAt("eye and target coincide"));
        }
        let z = forward / fnorm;
        let right = z.cross(&up);
        let rnorm = right.norm();
        if rnorm <= 1e-9 * up.norm() || up.norm() == 0.0 {
            return Err(CameraError::DegenerateLookAt(
                "up is zero or parallel to the viewing direction",
            ));
        }
        let x = right / rnorm;
        let y = z.cross(&x);
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        Camera::new(intrinsics, r, -(r * eye))
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The world→camera rotation R.
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    /// The world→camera translation t.
    pub fn translation(&self) -> &Vector3<f64> {
        &self.translation
    }

    /// The optical centre in world coordinates, −Rᵀ·t.
    pub fn centre(&self) -> Vector3<f64> {
        -(self.rotation.transpose() * self.translation)
    }

    /// The 3×4 projection matrix P = K·[R | t] (pixels).
    pub fn projection_matrix(&self) -> Matrix3x4<f64> {
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        rt.set_column(3, &self.translation);
        self.intrinsics.matrix() * rt
    }

    /// A world point in camera coordinates, R·X + t.
    pub fn to_camera(&self, point: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * point + self.translation
    }

    /// Depth of a world point along the optical axis (negative behind the camera).
    pub fn depth(&self, point: &Vector3<f64>) -> f64 {
        self.rotation.row(2).transpose().dot(point) + self.translation.z
    }

    /// The pixel a world point projects to, or `None` when it is not strictly in front of the
    /// camera (depth ≤ 0) or the result is not finite.
    pub fn project(&self, point: &Vector3<f64>) -> Option<Point2<f64>> {
        let c = self.to_camera(point);
        if c.z.is_nan() || c.z <= 0.0 {
            return None;
        }
        let (u, v) = self.intrinsics.denormalize(c.x / c.z, c.y / c.z);
        (u.is_finite() && v.is_finite()).then(|| Point2::new(u, v))
    }
}

/// Image size in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageSize {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

/// Which way a file's extrinsics map.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExtrinsicsConvention {
    /// `rotation`, `translation` are R, t with x_cam = R·X + t (the default).
    #[default]
    WorldToCamera,
    /// `rotation` has the camera axes as columns in the world; `translation` is the camera
    /// centre in the world.
    CameraToWorld,
}

/// Extrinsics as written in a camera file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtrinsicsSpec {
    /// How to read `rotation` and `translation`.
    #[serde(default)]
    pub convention: ExtrinsicsConvention,
    /// The rotation, as rows.
    #[serde(serialize_with = "flow_rows")]
    pub rotation: [[f64; 3]; 3],
    /// The translation (world→camera) or camera centre (camera→world), metres.
    #[serde(serialize_with = "flow_seq")]
    pub translation: [f64; 3],
}

// YAML output in flow style (`[a, b, c]`, `{fx: …}`); the wrappers are transparent newtypes for
// other serialisers, so JSON is unchanged.
fn flow_rows<S: serde::Serializer>(rows: &[[f64; 3]; 3], s: S) -> Result<S::Ok, S::Error> {
    rows.map(serde_saphyr::FlowSeq).serialize(s)
}

fn flow_seq<S: serde::Serializer>(v: &[f64; 3], s: S) -> Result<S::Ok, S::Error> {
    serde_saphyr::FlowSeq(v).serialize(s)
}

fn flow_map<S: serde::Serializer>(k: &Intrinsics, s: S) -> Result<S::Ok, S::Error> {
    serde_saphyr::FlowMap(k).serialize(s)
}

/// One camera as written in a camera file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Unique name.
    pub name: String,
    /// Image width in pixels (optional; give both or neither).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    /// Image height in pixels (optional; give both or neither).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
    /// Intrinsics.
    #[serde(serialize_with = "flow_map")]
    pub intrinsics: Intrinsics,
    /// Extrinsics.
    pub extrinsics: ExtrinsicsSpec,
}

/// A camera file: an ordered list of cameras.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFileSpec {
    /// The cameras, in view order.
    pub cameras: Vec<CameraSpec>,
}

impl CameraSpec {
    /// Builds and validates the camera and image size this entry describes.
    pub fn build(&self) -> Result<(Camera, Option<ImageSize>)> {
        let wrap = |e: CameraError| CameraError::Camera {
            camera: self.name.clone(),
            source: Box::new(e),
        };
        let k = self.intrinsics;
        let r = Matrix3::from_fn(|i, j| self.extrinsics.rotation[i][j]);
        let t = Vector3::from(self.extrinsics.translation);
        let camera = match self.extrinsics.convention {
            ExtrinsicsConvention::WorldToCamera => Camera::new(k, r, t),
            ExtrinsicsConvention::CameraToWorld => Camera::from_pose(k, r, t),
        }
        .map_err(wrap)?;
        let size = match (self.width, self.height) {
            (None, None) => None,
            (Some(_), None) => return Err(wrap(CameraError::PartialImageSize { given: "width" })),
            (None, Some(_)) => return Err(wrap(CameraError::PartialImageSize { given: "height" })),
            (Some(width), Some(height)) => {
                for (field, v) in [("width", width), ("height", height)] {
                    if v == 0 {
                        return Err(wrap(CameraError::InvalidValue {
                            field,
                            value: 0.0,
                            reason: "must be > 0",
                        }));
                    }
                }
                Some(ImageSize { width, height })
            }
        };
        Ok((camera, size))
    }

    /// The file entry for a camera (world→camera convention).
    pub fn from_camera(name: &str, camera: &Camera, size: Option<ImageSize>) -> Self {
        let r = camera.rotation();
        CameraSpec {
            name: name.to_string(),
            width: size.map(|s| s.width),
            height: size.map(|s| s.height),
            intrinsics: *camera.intrinsics(),
            extrinsics: ExtrinsicsSpec {
                convention: ExtrinsicsConvention::WorldToCamera,
                rotation: [0, 1, 2].map(|i| [r[(i, 0)], r[(i, 1)], r[(i, 2)]]),
                translation: [
                    camera.translation().x,
                    camera.translation().y,
                    camera.translation().z,
                ],
            },
        }
    }
}

/// Camera file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileFormat {
    /// JSON (`.json`).
    Json,
    /// YAML (`.yaml`, `.yml`).
    Yaml,
}

impl FileFormat {
    /// The format a file's extension names (case-insensitive).
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("json") => Ok(FileFormat::Json),
            Some("yaml") | Some("yml") => Ok(FileFormat::Yaml),
            _ => Err(CameraError::UnknownExtension {
                path: path.to_path_buf(),
            }),
        }
    }

    fn text_origin(self) -> &'static str {
        match self {
            FileFormat::Json => "<json text>",
            FileFormat::Yaml => "<yaml text>",
        }
    }
}

impl fmt::Display for FileFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FileFormat::Json => "JSON",
            FileFormat::Yaml => "YAML",
        })
    }
}

/// An ordered set of named cameras (the order is the view index), each with an optional image
/// size.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraSet {
    names: Vec<String>,
    cameras: Vec<Camera>,
    sizes: Vec<Option<ImageSize>>,
}

impl CameraSet {
    /// An empty set.
    pub fn new() -> Self {
        CameraSet::default()
    }

    /// Appends a camera; fails for an empty or duplicate name.
    pub fn push(
        &mut self,
        name: impl Into<String>,
        camera: Camera,
        size: Option<ImageSize>,
    ) -> Result<()> {
        let name = name.into();
        if name.is_empty() {
            return Err(CameraError::EmptyName);
        }
        if self.names.contains(&name) {
            return Err(CameraError::DuplicateName(name));
        }
        self.names.push(name);
        self.cameras.push(camera);
        self.sizes.push(size);
        Ok(())
    }

    /// Number of cameras.
    pub fn len(&self) -> usize {
        self.cameras.len()
    }

    /// True when there are no cameras.
    pub fn is_empty(&self) -> bool {
        self.cameras.is_empty()
    }

    /// The cameras in view order.
    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// The names in view order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The image size of view `index`, if known (`None` also for an index out of range).
    pub fn image_size(&self, index: usize) -> Option<ImageSize> {
        self.sizes.get(index).copied().flatten()
    }

    /// The view index of a camera name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// The camera with a name.
    pub fn get(&self, name: &str) -> Option<&Camera> {
        self.index_of(name).map(|i| &self.cameras[i])
    }

    /// (name, camera, image size) in view order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Camera, Option<ImageSize>)> {
        self.names
            .iter()
            .zip(&self.cameras)
            .zip(&self.sizes)
            .map(|((n, c), s)| (n.as_str(), c, *s))
    }

    /// Builds a set from the file structure, validating every camera.
    pub fn from_spec(spec: &CameraFileSpec) -> Result<Self> {
        let mut set = CameraSet::new();
        for entry in &spec.cameras {
            let (camera, size) = entry.build()?;
            set.push(entry.name.clone(), camera, size)?;
        }
        Ok(set)
    }

    /// The file structure for this set.
    pub fn to_spec(&self) -> CameraFileSpec {
        CameraFileSpec {
            cameras: self
                .iter()
                .map(|(n, c, s)| CameraSpec::from_camera(n, c, s))
                .collect(),
        }
    }

    /// Parses JSON or YAML text (errors name it `<json text>` / `<yaml text>`).
    pub fn from_str_as(text: &str, format: FileFormat) -> Result<Self> {
        Self::parse(text, format, format.text_origin())
    }

    /// Serialises to JSON or YAML text.
    pub fn to_string_as(&self, format: FileFormat) -> Result<String> {
        let spec = self.to_spec();
        match format {
            FileFormat::Json => serde_json::to_string_pretty(&spec).map_err(|e| e.to_string()),
            FileFormat::Yaml => serde_saphyr::to_string(&spec).map_err(|e| e.to_string()),
        }
        .map_err(|message| CameraError::Serialize {
            format: match format {
                FileFormat::Json => "JSON",
                FileFormat::Yaml => "YAML",
            },
            message,
        })
    }

    /// Loads a `.json`, `.yaml` or `.yml` camera file (format chosen by extension).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let format = FileFormat::from_path(path)?;
        let text = std::fs::read_to_string(path).map_err(|source| CameraError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, format, &path.display().to_string())
    }

    /// Writes a `.json`, `.yaml` or `.yml` camera file (format chosen by extension).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let text = self.to_string_as(FileFormat::from_path(path)?)?;
        std::fs::write(path, text).map_err(|source| CameraError::Write {
            path: path.to_path_buf(),
            source,
        })
    }

    fn parse(text: &str, format: FileFormat, origin: &str) -> Result<Self> {
        let parsed: std::result::Result<CameraFileSpec, String> = match format {
            FileFormat::Json => serde_json::from_str(text).map_err(|e| e.to_string()),
            FileFormat::Yaml => serde_saphyr::from_str(text).map_err(|e| e.to_string()),
        };
        let parsed = parsed.map_err(|e| nestdex_core::suggest_field(&e));
        match parsed {
            Ok(spec) => Self::from_spec(&spec).map_err(|e| CameraError::File {
                origin: origin.to_string(),
                source: Box::new(e),
            }),
            Err(message) => Err(CameraError::Parse {
                origin: origin.to_string(),
                camera: failing_entry(text, format),
                message,
            }),
        }
    }
}

/// The name (or "#index") of the first camera entry that does not deserialise, when the text
/// parses as a generic document with a `cameras` list.
fn failing_entry(text: &str, format: FileFormat) -> Option<String> {
    let doc: serde_json::Value = match format {
        FileFormat::Json => serde_json::from_str(text).ok()?,
        FileFormat::Yaml => serde_saphyr::from_str(text).ok()?,
    };
    let entries = doc.get("cameras")?.as_array()?;
    entries.iter().enumerate().find_map(|(i, entry)| {
        CameraSpec::deserialize(entry).err().map(|_| {
            entry
                .get("name")
                .and_then(|n| n.as_str())
                .map_or_else(|| format!("#{i}"), str::to_string)
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics::new(600.0, 610.0, 320.0, 240.0).unwrap()
    }

    #[test]
    fn look_at_axes_and_projection() {
        let cam = Camera::look_at(
            k(),
            Vector3::new(0.0, -0.6, 0.0),
            Vector3::zeros(),
            Vector3::z(),
        )
        .unwrap();
        // Right is +x, down is −z in the world.
        let p = cam.project(&Vector3::new(0.01, 0.0, 0.0)).unwrap();
        assert!((p.x - (320.0 + 600.0 * 0.01 / 0.6)).abs() < 1e-9 && (p.y - 240.0).abs() < 1e-9);
        let p = cam.project(&Vector3::new(0.0, 0.0, 0.01)).unwrap();
        assert!(p.y < 240.0);
        assert!((cam.centre() - Vector3::new(0.0, -0.6, 0.0)).norm() < 1e-15);
        assert!((cam.depth(&Vector3::zeros()) - 0.6).abs() < 1e-15);
        assert!(cam.project(&Vector3::new(0.0, -0.6, 0.0)).is_none());
        // P·[X 1] agrees with project().
        let x = Vector3::new(0.03, 0.1, -0.02);
        let h = cam.projection_matrix() * x.push(1.0);
        let p = cam.project(&x).unwrap();
        assert!((h.x / h.z - p.x).abs() < 1e-9 && (h.y / h.z - p.y).abs() < 1e-9);
        assert!(matches!(
            Camera::look_at(k(), Vector3::zeros(), Vector3::z(), Vector3::z()),
            Err(CameraError::DegenerateLookAt(_))
        ));
    }

    #[test]
    fn pose_and_extrinsics_agree() {
        let a = Camera::look_at(
            k(),
            Vector3::new(0.3, -0.5, 0.2),
            Vector3::new(0.0, 0.0, 0.05),
            Vector3::z(),
        )
        .unwrap();
        let b = Camera::from_pose(k(), a.rotation().transpose(), a.centre()).unwrap();
        assert!((a.translation() - b.translation()).norm() < 1e-15);
    }

    #[test]
    fn rejects_bad_parameters() {
        let e = Intrinsics::new(0.0, 1.0, 0.0, 0.0).unwrap_err().to_string();
        assert_eq!(e, "fx = 0 is invalid: must be finite and > 0");
        let mut r = Matrix3::identity();
        r[(0, 1)] = 0.01;
        let e = Camera::new(k(), r, Vector3::zeros()).unwrap_err();
        assert!(
            e.to_string().starts_with("rotation is not orthonormal"),
            "{e}"
        );
        let e = Camera::new(k(), -Matrix3::identity(), Vector3::zeros()).unwrap_err();
        assert!(e.to_string().contains("det = -1"), "{e}");
        let e = Camera::new(k(), Matrix3::identity(), Vector3::new(0.0, f64::NAN, 0.0));
        assert_eq!(
            e.unwrap_err().to_string(),
            "translation = NaN is invalid: must be finite"
        );
    }
}
