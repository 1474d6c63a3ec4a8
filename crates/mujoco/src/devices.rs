//! The hardware traits over one shared [`MjWorld`]: [`MjArm`], [`MjHand`] and [`MjCamera`];
//! and a user's own hand running alone ([`MjByoHand`]).
//!
//! As on `nestdex-sim`, the world advances one control period when every pair's hand has been
//! commanded since the last period (the copilot and the autonomous runner command each pair's
//! arm, then its hand, every step); reads return the state as of the last period. The hand's
//! position read-out is the motor angle θ, its effort the actuator force τ_s.

use std::sync::{Arc, Mutex, MutexGuard};

use nalgebra::Vector3;
use nestdex_core::JointState;
use nestdex_hardware::{Camera, DexterousHand, ErrorKind, ErrorType, FollowerArm, Frame};

use crate::engine::{MjHandModel, MjWorld};
use crate::scene::Placement;

/// A MuJoCo device's error.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("MuJoCo {device} of pair {pair}: {message}")]
pub struct MjDeviceError {
    /// Which device.
    pub device: &'static str,
    /// Which pair.
    pub pair: usize,
    /// What happened.
    pub message: String,
    /// Its kind.
    pub kind: ErrorKind,
}

impl nestdex_hardware::Error for MjDeviceError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

/// Called with the world after every control period (to mirror its state elsewhere).
pub type Observer = Box<dyn FnMut(&MjWorld) + Send>;

/// The world and which hands were commanded this period.
pub struct Shared {
    /// The world.
    pub world: MjWorld,
    commanded: Vec<bool>,
    observer: Option<Observer>,
}

/// A world shared by the device handles.
pub type SharedMjWorld = Arc<Mutex<Shared>>;

/// Shares `world` between device handles.
pub fn share(world: MjWorld) -> SharedMjWorld {
    let n = world.pair_count();
    Arc::new(Mutex::new(Shared {
        world,
        commanded: vec![false; n],
        observer: None,
    }))
}

/// Shares `world` between device handles; `observer` sees it after every control period.
pub fn share_observed(world: MjWorld, observer: Observer) -> SharedMjWorld {
    let n = world.pair_count();
    Arc::new(Mutex::new(Shared {
        world,
        commanded: vec![false; n],
        observer: Some(observer),
    }))
}

fn lock<'a>(
    w: &'a SharedMjWorld,
    device: &'static str,
    pair: usize,
) -> Result<MutexGuard<'a, Shared>, MjDeviceError> {
    w.lock().map_err(|_| MjDeviceError {
        device,
        pair,
        message: "the simulation panicked".into(),
        kind: ErrorKind::Disconnected,
    })
}

/// Refuses a command of the wrong length, with a non-finite value (`InvalidCommand`) or outside
/// the joint limits (`LimitViolation`), as `nestdex-sim`'s devices do.
fn check(
    device: &'static str,
    pair: usize,
    q: &[f64],
    limits: &[(f64, f64)],
) -> Result<(), MjDeviceError> {
    let fail = |message: String, kind| MjDeviceError {
        device,
        pair,
        message,
        kind,
    };
    if q.len() != limits.len() {
        return Err(fail(
            format!("command of {} values for {} joints", q.len(), limits.len()),
            ErrorKind::InvalidCommand,
        ));
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(fail(
            format!("joint {i}'s command is not finite"),
            ErrorKind::InvalidCommand,
        ));
    }
    let outside = |j: usize| q[j] < limits[j].0 - 1e-9 || q[j] > limits[j].1 + 1e-9;
    if let Some(j) = (0..q.len()).find(|&j| outside(j)) {
        return Err(fail(
            format!(
                "joint {j} command {} outside [{}, {}]",
                q[j], limits[j].0, limits[j].1
            ),
            ErrorKind::LimitViolation,
        ));
    }
    Ok(())
}

fn engine_error(device: &'static str, pair: usize, e: crate::Error) -> MjDeviceError {
    MjDeviceError {
        device,
        pair,
        message: e.to_string(),
        kind: ErrorKind::Other,
    }
}

/// Pair `pair`'s arm (its effort read-out is zero: MuJoCo's arm servos are not instrumented).
pub struct MjArm {
    world: SharedMjWorld,
    pair: usize,
    limits: Vec<(f64, f64)>,
}

impl MjArm {
    /// The arm of pair `pair`, with these joint limits, in `world`.
    pub fn new(world: SharedMjWorld, pair: usize, limits: Vec<(f64, f64)>) -> Self {
        MjArm {
            world,
            pair,
            limits,
        }
    }
}

impl ErrorType for MjArm {
    type Error = MjDeviceError;
}

impl FollowerArm for MjArm {
    fn dof(&self) -> usize {
        self.limits.len()
    }
    fn command(&mut self, q: &[f64]) -> Result<(), MjDeviceError> {
        check("arm", self.pair, q, &self.limits)?;
        lock(&self.world, "arm", self.pair)?
            .world
            .command_arm(self.pair, q)
            .map_err(|e| engine_error("arm", self.pair, e))
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), MjDeviceError> {
        let s = lock(&self.world, "arm", self.pair)?;
        let n = self.limits.len();
        state.q.resize(n, 0.0);
        state.effort.resize(n, 0.0);
        s.world.arm_positions(self.pair, &mut state.q);
        state.effort.fill(0.0);
        Ok(())
    }
}

/// Pair `pair`'s hand.
pub struct MjHand {
    world: SharedMjWorld,
    pair: usize,
    limits: Vec<(f64, f64)>,
}

impl MjHand {
    /// The hand of pair `pair` with these joint limits, in `world`.
    pub fn new(world: SharedMjWorld, pair: usize, limits: Vec<(f64, f64)>) -> Self {
        MjHand {
            world,
            pair,
            limits,
        }
    }

    /// The world it drives.
    pub fn world(&self) -> &SharedMjWorld {
        &self.world
    }

    /// Its pair.
    pub fn pair(&self) -> usize {
        self.pair
    }
}

impl ErrorType for MjHand {
    type Error = MjDeviceError;
}

impl DexterousHand for MjHand {
    fn dof(&self) -> usize {
        self.limits.len()
    }
    fn limits(&self) -> &[(f64, f64)] {
        &self.limits
    }
    /// Sets the hand's targets; when every pair's hand has been commanded, runs one control
    /// period.
    fn command(&mut self, q: &[f64]) -> Result<(), MjDeviceError> {
        check("hand", self.pair, q, &self.limits)?;
        let mut s = lock(&self.world, "hand", self.pair)?;
        s.world
            .command_hand(self.pair, q)
            .map_err(|e| engine_error("hand", self.pair, e))?;
        s.commanded[self.pair] = true;
        if s.commanded.iter().all(|c| *c) {
            s.commanded.fill(false);
            s.world
                .step()
                .map_err(|e| engine_error("hand", self.pair, e))?;
            let Shared {
                world, observer, ..
            } = &mut *s;
            if let Some(observe) = observer {
                observe(world);
            }
        }
        Ok(())
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), MjDeviceError> {
        let n = self.limits.len();
        let s = lock(&self.world, "hand", self.pair)?;
        state.q.resize(n, 0.0);
        state.effort.resize(n, 0.0);
        s.world.hand_motor_positions(self.pair, &mut state.q);
        s.world.hand_efforts(self.pair, &mut state.effort);
        Ok(())
    }
}

/// A user's own hand ([`MjHandModel`], an MJCF prepared by [`crate::byo`]) as a
/// [`DexterousHand`], for the copilot or the autonomous runner: every accepted command runs one
/// control period; reads return the state after the last one (the joint angles and the actuator
/// forces, in the mapping's command order). Commands of the wrong length, non-finite or outside
/// the joints' ranges are refused as [`MjHand`] refuses them, and change nothing.
pub struct MjByoHand {
    model: MjHandModel,
    limits: Vec<(f64, f64)>,
}

impl MjByoHand {
    /// The device over `model`, limited to its joints' ranges.
    pub fn new(model: MjHandModel) -> Self {
        let limits = model.limits().to_vec();
        MjByoHand { model, limits }
    }

    /// The running model.
    pub fn model(&self) -> &MjHandModel {
        &self.model
    }

    /// The running model, to read what the device does not (contacts, MuJoCo's data).
    pub fn model_mut(&mut self) -> &mut MjHandModel {
        &mut self.model
    }
}

impl ErrorType for MjByoHand {
    type Error = MjDeviceError;
}

impl DexterousHand for MjByoHand {
    fn dof(&self) -> usize {
        self.limits.len()
    }
    fn limits(&self) -> &[(f64, f64)] {
        &self.limits
    }
    /// Sets the targets and runs one control period.
    fn command(&mut self, q: &[f64]) -> Result<(), MjDeviceError> {
        check("hand", 0, q, &self.limits)?;
        self.model
            .command(q)
            .and_then(|()| self.model.step())
            .map_err(|e| engine_error("hand", 0, e))
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), MjDeviceError> {
        let n = self.limits.len();
        state.q.resize(n, 0.0);
        state.effort.resize(n, 0.0);
        self.model.positions(&mut state.q);
        self.model.efforts(&mut state.effort);
        Ok(())
    }
}

/// The wrist camera's settings (those of `nestdex-sim`'s camera).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSpec {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// Horizontal field of view (degrees).
    pub fov_deg: f64,
    /// The camera in the palm frame: it looks along its +z, columns along +x, rows along +y.
    pub pose_in_palm: Placement,
}

// The embedded simulator's camera colours (sky, table checker), so both platforms' images look
// alike to a policy.
const SKY: [f64; 3] = [150.0, 170.0, 190.0];
const TABLE_A: [f64; 3] = [180.0, 150.0, 110.0];
const TABLE_B: [f64; 3] = [160.0, 130.0, 95.0];

fn shade(colour: [f64; 3], normal: &Vector3<f64>) -> [f64; 3] {
    let light = Vector3::new(0.3, 0.25, 1.0).normalize();
    let k = 0.35 + 0.65 * normal.dot(&light).abs();
    colour.map(|c| c * k)
}

impl MjWorld {
    /// Renders pair `pair`'s wrist camera into `rgb` by casting one ray per pixel with
    /// `mj_multiRay` (no GL context needed): the table with a 5 cm checker, target discs, objects
    /// and the fingers, Lambertian-shaded; the palm's capsules (geom group 3) are not drawn.
    pub fn render(&mut self, pair: usize, camera: &CameraSpec, rgb: &mut Vec<u8>) {
        let cam = {
            let palm = self.palm(pair);
            Placement {
                rot: palm.rot * camera.pose_in_palm.rot,
                pos: palm.pos + palm.rot * camera.pose_in_palm.pos,
            }
        };
        self.render_from(&cam, camera, true, rgb);
    }

    /// Renders the scene as a camera at `cam` (world pose; looking along its +z) sees it, at
    /// `camera`'s size and field of view (its mount is ignored); the palms' capsules are drawn
    /// unless `hide_palms` (a view of the scene from outside the hand).
    pub fn render_from(
        &mut self,
        cam: &Placement,
        camera: &CameraSpec,
        hide_palms: bool,
        rgb: &mut Vec<u8>,
    ) {
        let (w, h) = (camera.width, camera.height);
        let f = 0.5 * w as f64 / (0.5 * camera.fov_deg.to_radians()).tan();
        let mut dirs = Vec::with_capacity(w * h);
        for row in 0..h {
            for col in 0..w {
                let d = Vector3::new(
                    (col as f64 + 0.5 - 0.5 * w as f64) / f,
                    (row as f64 + 0.5 - 0.5 * h as f64) / f,
                    1.0,
                )
                .normalize();
                let d = cam.rot * d;
                dirs.push([d.x, d.y, d.z]);
            }
        }
        let mut normals = vec![[0.0; 3]; dirs.len()];
        let groups = [1u8, 1, 1, u8::from(!hide_palms), 1, 1];
        let origin = [cam.pos.x, cam.pos.y, cam.pos.z];
        let (hits, dist) = self.data_mut().multi_ray(
            &origin,
            &dirs,
            Some(&groups),
            true,
            None,
            10.0,
            Some(&mut normals),
        );
        let table = self.table_geom();
        let rgba = self.model().geom_rgba();
        rgb.clear();
        rgb.reserve(w * h * 3);
        for (i, hit) in hits.iter().enumerate() {
            let colour = match *hit {
                None => SKY,
                Some(g) => {
                    let n = Vector3::from(normals[i]);
                    if Some(g) == table {
                        let p = cam.pos + Vector3::from(dirs[i]) * dist[i];
                        let checker = ((p.x / 0.05).floor() + (p.y / 0.05).floor()) as i64;
                        let c = if checker.rem_euclid(2) == 0 {
                            TABLE_A
                        } else {
                            TABLE_B
                        };
                        shade(c, &n)
                    } else {
                        let c = rgba[g];
                        shade([c[0], c[1], c[2]].map(|v| f64::from(v) * 255.0), &n)
                    }
                }
            };
            rgb.extend(colour.iter().map(|c| c.round().clamp(0.0, 255.0) as u8));
        }
    }
}

/// Pair `pair`'s wrist camera: renders the world on every read.
pub struct MjCamera {
    world: SharedMjWorld,
    pair: usize,
    spec: CameraSpec,
}

impl MjCamera {
    /// The camera of pair `pair` in `world`.
    pub fn new(world: SharedMjWorld, pair: usize, spec: CameraSpec) -> Self {
        MjCamera { world, pair, spec }
    }
}

impl ErrorType for MjCamera {
    type Error = MjDeviceError;
}

impl Camera for MjCamera {
    fn size(&self) -> (usize, usize) {
        (self.spec.width, self.spec.height)
    }
    fn read_frame(&mut self, frame: &mut Frame) -> Result<(), MjDeviceError> {
        let mut s = lock(&self.world, "camera", self.pair)?;
        frame.image.width = self.spec.width;
        frame.image.height = self.spec.height;
        s.world.render(self.pair, &self.spec, &mut frame.image.rgb);
        frame.timestamp = s.world.time();
        Ok(())
    }
}
