//! The simulated scene: arm–hand pairs, objects on a table, target regions; contact, grasping,
//! slipping, dropping and crushing; one control period per [`World::step`].

use nalgebra::{Matrix3xX, Vector3};
use nestdex_kinematics::{FkState, KinematicTree, robots};
use serde::{Deserialize, Serialize};

use crate::geometry::{Pose, capsule_contact};
use crate::hand::{HandParams, HandState};
use crate::objects::ObjectSpec;
use crate::rng::Rng;

/// Standard gravity (m/s²).
pub const GRAVITY: f64 = 9.81;

/// Parameters of the arm's joint servos (a critically damped second-order response with a
/// velocity limit).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArmParams {
    /// Natural frequency (rad/s).
    pub omega: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Joint speed limit (rad/s).
    pub max_speed: f64,
    /// Nominal reflected inertia for the effort read-out (kg·m²).
    pub inertia: f64,
    /// Position read-out noise (rad).
    pub position_sigma: f64,
}

impl Default for ArmParams {
    fn default() -> Self {
        ArmParams {
            omega: 30.0,
            zeta: 1.0,
            max_speed: 2.0,
            inertia: 0.3,
            position_sigma: 1e-4,
        }
    }
}

/// Simulation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    /// Control rate (Hz): one [`World::step`] is one period.
    pub rate_hz: f64,
    /// Physics substeps per control period (20 at 100 Hz: 2 kHz).
    pub substeps: usize,
    /// The hands.
    pub hand: HandParams,
    /// The arms.
    pub arm: ArmParams,
    /// Opposition limit of a grip: the net normal force may be at most this fraction of the
    /// sum of normal force magnitudes (contacts must press from opposing sides).
    pub grip_opposition: f64,
    /// Slip distance (m) after which a held object is lost.
    pub max_slip: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            rate_hz: 100.0,
            substeps: 20,
            hand: HandParams::default(),
            arm: ArmParams::default(),
            grip_opposition: 0.6,
            max_slip: 0.02,
        }
    }
}

/// How an object is supported.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Support {
    /// On the table: it rests on a stiff spring–damper and a high-friction mat holds it in
    /// place horizontally (hands press on it but do not push it away).
    Resting,
    /// In pair `pair`'s hand at `rel` (object pose in the palm frame): it moves with the palm
    /// and slips down (in the world) while μ·ΣF_n < m·g.
    Held {
        /// The holding pair.
        pair: usize,
        /// Object pose in the palm frame.
        rel: Pose,
        /// Current slip speed (m/s).
        slip_speed: f64,
    },
    /// Falling straight down at `vz` (m/s).
    Falling {
        /// Vertical speed (m/s, negative down).
        vz: f64,
    },
}

/// An object in the scene and what happened to it.
///
/// The grasp model is quasi-static: a resting object stays where it is placed; it is picked up
/// (moves with the palm) once the hand's contacts can carry its weight by Coulomb friction,
/// μ·ΣF_n ≥ m·g, with at least two separate contacts; while held it slips down whenever
/// μ·ΣF_n < m·g and falls when no contact is left. The balance of the grasp's forces and the
/// object's rotation are not resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneObject {
    /// Its physical description (its shape changes when crushed).
    pub spec: ObjectSpec,
    /// World pose.
    pub pose: Pose,
    /// Linear velocity (m/s, vertical while resting or falling).
    pub vel: Vector3<f64>,
    /// How it is supported.
    pub support: Support,
    /// Crushed (a fragile object squeezed above its crush force).
    pub crushed: bool,
    /// Dropped: it was lifted in a hand by more than 1 cm and then fell free from more than
    /// 1 cm up (a placement, let go just above the table, is not a drop).
    pub dropped: bool,
    /// Sum of the hands' contact normal forces at the last substep (N).
    pub normal_force: f64,
    /// Largest `normal_force` seen (N).
    pub peak_force: f64,
    /// Normal force of the table at the last substep (N).
    pub table_force: f64,
    /// The pair whose hand holds the object off the table, if any.
    pub held_by: Option<usize>,
    /// Total distance slipped in a hand (m).
    pub slip: f64,
    /// Separate contacts (capsules touching) at the last substep.
    pub contacts: usize,
    /// Largest `lift` reached while held (m).
    pub max_lift: f64,
}

impl SceneObject {
    /// Height of the object's centre above its resting height (m).
    pub fn lift(&self) -> f64 {
        self.pose.pos.z - self.spec.rest_height()
    }

    /// Held off the table by some hand.
    pub fn is_held(&self) -> bool {
        self.held_by.is_some()
    }
}

/// A target region on the table: a disc.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// Centre (x, y) on the table (m).
    pub centre: [f64; 2],
    /// Radius (m).
    pub radius: f64,
    /// Colour in the camera image.
    pub colour: [u8; 3],
}

impl Target {
    /// Whether a point's (x, y) lies in the disc.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (p.x - self.centre[0]).hypot(p.y - self.centre[1]) <= self.radius
    }
}

pub use nestdex_kinematics::robots::{HandCapsule, hand_capsules};

/// One arm–hand pair's simulated state.
#[derive(Clone, Debug)]
pub struct PairSim {
    /// Arm base pose in the world.
    pub base: Pose,
    /// Arm joint positions.
    pub arm_q: Vec<f64>,
    /// Arm joint velocities.
    pub arm_qd: Vec<f64>,
    /// Arm command.
    pub arm_command: Vec<f64>,
    /// Arm servo accelerations of the last substep (for the effort read-out).
    pub arm_acc: Vec<f64>,
    /// The hand.
    pub hand: HandState,
    /// Commanded since the last step.
    pub hand_commanded: bool,
    arm_fk: FkState,
    hand_fk: FkState,
    palm: Pose,
}

impl PairSim {
    /// The palm pose in the world (as of the last substep).
    pub fn palm(&self) -> &Pose {
        &self.palm
    }

    /// The hand's forward kinematics (palm frame) at the link angles of the last substep.
    pub fn hand_fk(&self) -> &FkState {
        &self.hand_fk
    }
}

/// Where the hand sits on the arm's flange.
pub fn palm_mount() -> Pose {
    Pose::translation(0.0, 0.0, 0.012)
}

/// The whole simulated scene.
pub struct World {
    config: WorldConfig,
    arm_tree: KinematicTree,
    hand_tree: KinematicTree,
    flange: usize,
    capsules: Vec<HandCapsule>,
    pairs: Vec<PairSim>,
    objects: Vec<SceneObject>,
    targets: Vec<Target>,
    rng: Rng,
    time: f64,
    steps: u64,
    // Friction anchors: (pair, capsule, object) → contact anchor in the object frame.
    anchors: Vec<Option<Vector3<f64>>>,
    // Workspaces.
    jac: Matrix3xX<f64>,
    contact_torque: Vec<f64>,
    object_force: Vec<Vector3<f64>>,
    force_by_pair: Vec<Vec<f64>>,
    contact_count: Vec<usize>,
    capsule_force: Vec<f64>,
    palm_prev: Vec<Pose>,
}

/// One pair's state for [`World::mirror`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MirroredPair {
    /// Arm joints.
    pub arm_q: Vec<f64>,
    /// Hand motor angles θ.
    pub hand_motor: Vec<f64>,
    /// Finger-link angles q.
    pub hand_link: Vec<f64>,
    /// Servo torques τ_s.
    pub hand_torque: Vec<f64>,
}

/// One object's state for [`World::mirror`].
#[derive(Clone, Debug, PartialEq)]
pub struct MirroredObject {
    /// World pose.
    pub pose: Pose,
    /// Per pair: contacts with its hand and their summed normal force (N).
    pub hand: Vec<(usize, f64)>,
    /// Per pair: the normal force (N) on each link of its hand, by the hand tree's link
    /// index (empty: not measured; [`World::finger_force`] then reads 0).
    pub hand_links: Vec<Vec<f64>>,
    /// The table's normal force (N).
    pub table_force: f64,
}

/// A control period's state measured by another physics engine ([`World::mirror`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mirrored {
    /// Per pair.
    pub pairs: Vec<MirroredPair>,
    /// Per object.
    pub objects: Vec<MirroredObject>,
}

/// The initial state of one pair.
#[derive(Clone, Debug, PartialEq)]
pub struct PairInit {
    /// Arm base pose in the world.
    pub base: Pose,
    /// Initial arm joints.
    pub arm_q: Vec<f64>,
    /// Initial hand joints.
    pub hand_q: Vec<f64>,
}

/// Table contact: stiffness (N/m) and damping ratio.
const TABLE_K: f64 = 20_000.0;
const TABLE_ZETA: f64 = 0.8;
/// Finger–table contact stiffness (N/m) and damping (N·s/m).
const FINGER_TABLE_K: f64 = 3000.0;
const FINGER_TABLE_C: f64 = 3.0;

/// Anchored Coulomb friction: the tangential force that pulls `point` (world) back to its
/// anchor, capped at μ·F_n; a capped (sliding) contact drags its anchor along. Returns the
/// tangential force on the body that owns `point`, and the new anchor (world).
fn anchored_friction(
    point: &Vector3<f64>,
    anchor: Option<Vector3<f64>>,
    normal: &Vector3<f64>,
    v_rel: &Vector3<f64>,
    fn_: f64,
    (mu, k, c): (f64, f64, f64),
) -> (Vector3<f64>, Vector3<f64>) {
    let anchor = anchor.unwrap_or(*point);
    let d = point - anchor;
    let dt = d - normal * normal.dot(&d);
    let vt = v_rel - normal * normal.dot(v_rel);
    let mut ft = -dt * k - vt * c;
    let cap = mu * fn_;
    let mag = ft.norm();
    if mag > cap {
        ft *= cap / mag;
        // Sliding: the anchor follows so the spring alone would give the capped force.
        return (ft, point + ft / k);
    }
    (ft, anchor)
}

impl World {
    /// A scene with `pairs`, `objects` (spec and pose) and `targets`; `seed` drives the read-out
    /// noise.
    pub fn new(
        config: WorldConfig,
        pairs: Vec<PairInit>,
        objects: Vec<(ObjectSpec, Pose)>,
        targets: Vec<Target>,
        seed: u64,
    ) -> Self {
        let arm_tree = robots::arm();
        let hand_tree = robots::hand();
        // The built-in arm names its last link `flange`.
        let flange = arm_tree.link("flange").unwrap_or(arm_tree.link_count() - 1);
        let capsules = hand_capsules(&hand_tree);
        let (hl, hu) = (hand_tree.lower_limits(), hand_tree.upper_limits());
        let pairs: Vec<PairSim> = pairs
            .into_iter()
            .map(|p| {
                let mut arm_q = p.arm_q.clone();
                arm_tree.clamp_to_limits(&mut arm_q);
                let n = arm_q.len();
                let mut pair = PairSim {
                    base: p.base,
                    arm_command: arm_q.clone(),
                    arm_qd: vec![0.0; n],
                    arm_acc: vec![0.0; n],
                    arm_q,
                    hand: HandState::new(&p.hand_q, &hl, &hu),
                    hand_commanded: false,
                    arm_fk: FkState::new(&arm_tree),
                    hand_fk: FkState::new(&hand_tree),
                    palm: Pose::identity(),
                };
                Self::update_kinematics(&arm_tree, &hand_tree, flange, &mut pair);
                pair
            })
            .collect();
        let n_obj = objects.len();
        let n_pairs = pairs.len();
        World {
            jac: Matrix3xX::zeros(hand_tree.dof()),
            contact_torque: vec![0.0; hand_tree.dof()],
            object_force: vec![Vector3::zeros(); n_obj],
            force_by_pair: vec![vec![0.0; n_pairs]; n_obj],
            contact_count: vec![0; n_obj],
            capsule_force: vec![0.0; n_pairs * capsules.len()],
            anchors: vec![None; n_pairs * capsules.len() * n_obj],
            palm_prev: pairs.iter().map(|p| p.palm).collect(),
            objects: objects
                .into_iter()
                .map(|(spec, pose)| SceneObject {
                    spec,
                    pose,
                    vel: Vector3::zeros(),
                    crushed: false,
                    dropped: false,
                    normal_force: 0.0,
                    peak_force: 0.0,
                    table_force: spec.mass * GRAVITY,
                    support: Support::Resting,
                    held_by: None,
                    slip: 0.0,
                    contacts: 0,
                    max_lift: 0.0,
                })
                .collect(),
            config,
            arm_tree,
            hand_tree,
            flange,
            capsules,
            pairs,
            targets,
            rng: Rng::stream(seed, 0x5EED),
            time: 0.0,
            steps: 0,
        }
    }

    fn update_kinematics(
        arm: &KinematicTree,
        hand: &KinematicTree,
        flange: usize,
        p: &mut PairSim,
    ) {
        arm.forward_unchecked(&p.arm_q, &mut p.arm_fk);
        let f = Pose::new(*p.arm_fk.rotation(flange), *p.arm_fk.position(flange));
        p.palm = p.base.compose(&f).compose(&palm_mount());
        hand.forward_unchecked(&p.hand.link, &mut p.hand_fk);
    }

    /// Settings.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The arm description.
    pub fn arm_tree(&self) -> &KinematicTree {
        &self.arm_tree
    }

    /// The hand description.
    pub fn hand_tree(&self) -> &KinematicTree {
        &self.hand_tree
    }

    /// The hand's contact capsules.
    pub fn capsules(&self) -> &[HandCapsule] {
        &self.capsules
    }

    /// The pairs.
    pub fn pairs(&self) -> &[PairSim] {
        &self.pairs
    }

    /// Pair `k`, mutably (commands).
    pub fn pair_mut(&mut self, k: usize) -> &mut PairSim {
        &mut self.pairs[k]
    }

    /// The objects.
    pub fn objects(&self) -> &[SceneObject] {
        &self.objects
    }

    /// The target regions.
    pub fn targets(&self) -> &[Target] {
        &self.targets
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Control steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Pair `k`'s hand read-outs (motor positions and servo torques, with noise).
    pub fn read_hand(&mut self, k: usize, q: &mut [f64], effort: &mut [f64]) {
        let noise = self.config.hand.noise;
        self.pairs[k].hand.read(&noise, &mut self.rng, q, effort);
    }

    /// Pair `k`'s arm read-outs: joint positions with noise, and efforts (the servo
    /// acceleration times the nominal inertia).
    pub fn read_arm(&mut self, k: usize, q: &mut Vec<f64>, effort: &mut Vec<f64>) {
        let params = self.config.arm;
        q.clear();
        effort.clear();
        let p = &self.pairs[k];
        for (qj, aj) in p.arm_q.iter().zip(&p.arm_acc) {
            q.push(qj + params.position_sigma * self.rng.normal());
            effort.push(params.inertia * aj);
        }
    }

    /// Capsule `c` of pair `k`'s hand in the world: its segment's end points.
    pub fn capsule_world(&self, k: usize, c: &HandCapsule) -> (Vector3<f64>, Vector3<f64>) {
        let p = &self.pairs[k];
        let (a, b) = match c.link {
            Some(l) => (p.hand_fk.point(l, &c.a), p.hand_fk.point(l, &c.b)),
            None => (c.a, c.b),
        };
        (p.palm.apply(&a), p.palm.apply(&b))
    }

    /// Advances one control period: arm servos, hand servos, contacts and object motion at the
    /// physics rate; then what happened to each object (held, slipping, dropped).
    pub fn step(&mut self) {
        let n_sub = self.config.substeps.max(1);
        let dt = 1.0 / (self.config.rate_hz * n_sub as f64);
        for _ in 0..n_sub {
            self.substep(dt);
        }
        self.update_holds();
        for p in &mut self.pairs {
            p.hand_commanded = false;
        }
        self.time += dt * n_sub as f64;
        self.steps += 1;
    }

    fn substep(&mut self, dt: f64) {
        let ap = self.config.arm;
        for f in &mut self.object_force {
            *f = Vector3::zeros();
        }
        for row in &mut self.force_by_pair {
            row.fill(0.0);
        }
        self.contact_count.fill(0);
        self.capsule_force.fill(0.0);
        for k in 0..self.pairs.len() {
            {
                let lo = self.arm_tree.dofs();
                let p = &mut self.pairs[k];
                #[allow(clippy::needless_range_loop)] // five per-joint arrays in step
                for j in 0..p.arm_q.len() {
                    let acc = ap.omega * ap.omega * (p.arm_command[j] - p.arm_q[j])
                        - 2.0 * ap.zeta * ap.omega * p.arm_qd[j];
                    p.arm_acc[j] = acc;
                    p.arm_qd[j] = (p.arm_qd[j] + acc * dt).clamp(-ap.max_speed, ap.max_speed);
                    p.arm_q[j] += p.arm_qd[j] * dt;
                    let (l, u) = (lo[j].lower, lo[j].upper);
                    if p.arm_q[j] < l || p.arm_q[j] > u {
                        p.arm_q[j] = p.arm_q[j].clamp(l, u);
                        p.arm_qd[j] = 0.0;
                    }
                }
            }
            self.palm_prev[k] = self.pairs[k].palm;
            Self::update_kinematics(
                &self.arm_tree,
                &self.hand_tree,
                self.flange,
                &mut self.pairs[k],
            );
            self.contact_torque.fill(0.0);
            self.hand_contacts(k, dt);
            let torque = std::mem::take(&mut self.contact_torque);
            let params = &self.config.hand;
            self.pairs[k].hand.substep(params, &torque, dt);
            self.contact_torque = torque;
        }
        // Objects: support, integration, crushing.
        for o in 0..self.objects.len() {
            let obj = &mut self.objects[o];
            let m = obj.spec.mass;
            let rest = obj.spec.rest_height();
            obj.table_force = 0.0;
            match obj.support {
                Support::Resting => {
                    let pen = rest - obj.pose.pos.z;
                    let c = 2.0 * TABLE_ZETA * (TABLE_K * m).sqrt();
                    let fn_ = (TABLE_K * pen - c * obj.vel.z).max(0.0);
                    obj.table_force = fn_;
                    obj.vel = Vector3::new(
                        0.0,
                        0.0,
                        obj.vel.z + (fn_ + self.object_force[o].z - m * GRAVITY) / m * dt,
                    );
                    obj.pose.pos.z += obj.vel.z * dt;
                }
                Support::Held { pair, rel, .. } => {
                    let palm = self.pairs[pair].palm;
                    let pose = palm.compose(&rel);
                    obj.vel = (pose.pos - obj.pose.pos) / dt;
                    obj.pose = pose;
                }
                Support::Falling { vz } => {
                    let vz = vz - GRAVITY * dt;
                    obj.pose.pos.z += vz * dt;
                    obj.vel = Vector3::new(0.0, 0.0, vz);
                    obj.support = if obj.pose.pos.z <= rest {
                        obj.pose.pos.z = rest;
                        obj.vel = Vector3::zeros();
                        Support::Resting
                    } else {
                        Support::Falling { vz }
                    };
                }
            }
            let sum: f64 = self.force_by_pair[o].iter().sum();
            obj.normal_force = sum;
            obj.peak_force = obj.peak_force.max(sum);
            obj.contacts = self.contact_count[o];
            if let Some(limit) = obj.spec.crush_force
                && !obj.crushed
                && sum > limit
            {
                obj.crushed = true;
                obj.spec.shape = obj.spec.shape.squeezed(0.8);
                obj.spec.stiffness *= 0.5;
            }
        }
    }

    /// Contact forces of pair `k`'s hand with the objects and the table: torques into
    /// `contact_torque`, forces on the objects into `object_force`.
    fn hand_contacts(&mut self, k: usize, dt: f64) {
        let World {
            pairs,
            capsules,
            hand_tree,
            jac,
            contact_torque,
            objects,
            anchors,
            object_force,
            force_by_pair,
            contact_count,
            capsule_force,
            palm_prev,
            ..
        } = self;
        let p = &pairs[k];
        let palm = p.palm;
        // Palm velocity by finite difference over the substep.
        let prev = palm_prev[k];
        let v_palm = (palm.pos - prev.pos) / dt;
        let dr = palm.rot * prev.rot.transpose();
        let omega = Vector3::new(
            dr[(2, 1)] - dr[(1, 2)],
            dr[(0, 2)] - dr[(2, 0)],
            dr[(1, 0)] - dr[(0, 1)],
        ) * (0.5 / dt);
        let n_caps = capsules.len();
        let n_obj = objects.len();
        // World velocity of a palm-frame point on capsule `c`; leaves its Jacobian in `jac`.
        let point_velocity =
            |c: &HandCapsule, point_palm: &Vector3<f64>, jac: &mut Matrix3xX<f64>| {
                let mut v_local = Vector3::zeros();
                if let Some(l) = c.link {
                    let local = p
                        .hand_fk
                        .rotation(l)
                        .tr_mul(&(point_palm - p.hand_fk.position(l)));
                    // Only fails on a wrong-sized buffer.
                    let _ = hand_tree.point_jacobian(&p.hand_fk, l, &local, jac);
                    for (j, qd) in p.hand.link_vel.iter().enumerate() {
                        v_local += jac.column(j) * *qd;
                    }
                }
                v_palm + omega.cross(&(palm.apply(point_palm) - palm.pos)) + palm.rot * v_local
            };
        let add_torque =
            |c: &HandCapsule, jac: &Matrix3xX<f64>, force_world: &Vector3<f64>, out: &mut [f64]| {
                if c.link.is_some() {
                    let f = palm.rot.tr_mul(force_world);
                    for (j, t) in out.iter_mut().enumerate() {
                        *t += jac.column(j).dot(&f);
                    }
                }
            };
        for (ci, c) in capsules.iter().enumerate() {
            let (a, b) = match c.link {
                Some(l) => (p.hand_fk.point(l, &c.a), p.hand_fk.point(l, &c.b)),
                None => (c.a, c.b),
            };
            let (aw, bw) = (palm.apply(&a), palm.apply(&b));
            // The table (z = 0) against the capsule's lower end (fingers only; the palm is
            // carried by the arm).
            let (low, low_palm) = if aw.z < bw.z { (aw, a) } else { (bw, b) };
            let pen = c.radius - low.z;
            if pen > 0.0 && c.link.is_some() {
                let v = point_velocity(c, &low_palm, jac);
                let fn_ = (FINGER_TABLE_K * pen - FINGER_TABLE_C * v.z).max(0.0);
                add_torque(c, jac, &Vector3::new(0.0, 0.0, fn_), contact_torque);
            }
            for o in 0..n_obj {
                let slot = (k * n_caps + ci) * n_obj + o;
                let obj = &objects[o];
                let reach = obj.spec.shape.bounding_radius() + c.radius;
                let mid = 0.5 * (aw + bw);
                if (mid - obj.pose.pos).norm() > reach + 0.5 * (bw - aw).norm() {
                    anchors[slot] = None;
                    continue;
                }
                let (ao, bo) = (obj.pose.inverse_apply(&aw), obj.pose.inverse_apply(&bw));
                let Some((depth, t, n_local)) =
                    capsule_contact(&obj.spec.shape, &ao, &bo, c.radius)
                else {
                    anchors[slot] = None;
                    continue;
                };
                let n = obj.pose.rot * n_local;
                let point = aw + (bw - aw) * t - n * c.radius;
                let point_palm = palm.inverse_apply(&point);
                let v_rel = point_velocity(c, &point_palm, jac) - obj.vel;
                let spec = obj.spec;
                let fn_ = (spec.stiffness * depth - spec.damping * n.dot(&v_rel)).max(0.0);
                if fn_ == 0.0 {
                    anchors[slot] = None;
                    continue;
                }
                let anchor_world = anchors[slot].map(|a| obj.pose.apply(&a));
                let (ft, anchor) = anchored_friction(
                    &point,
                    anchor_world,
                    &n,
                    &v_rel,
                    fn_,
                    (spec.friction, spec.stiffness, spec.damping),
                );
                anchors[slot] = Some(obj.pose.inverse_apply(&anchor));
                let on_finger = n * fn_ + ft;
                add_torque(c, jac, &on_finger, contact_torque);
                object_force[o] -= on_finger;
                force_by_pair[o][k] += fn_;
                contact_count[o] += 1;
                capsule_force[k * n_caps + ci] += fn_;
            }
        }
    }

    /// Takes one control period's state from another physics engine instead of stepping: the
    /// arms' joints, the hands' motor and link angles and servo torques, each object's pose and
    /// the contacts it has (per pair: contacts and normal force; the table's normal force).
    /// What the task judges and the scripted operator read is derived as [`World::step`] would
    /// derive it: an object is held by the pair touching it when it touches no table and is more
    /// than 1 mm up; `max_lift` while held; dropped when let go more than 1 cm up after a lift
    /// of more than 1 cm; `slip` is the furthest the object has slid down from where the palm
    /// would have carried it since the hold began. Objects are never crushed here, and the
    /// per-capsule contact forces of the embedded model read zero.
    pub fn mirror(&mut self, observed: &Mirrored) {
        let period = 1.0 / self.config.rate_hz;
        self.capsule_force.fill(0.0);
        self.contact_count.fill(0);
        for row in &mut self.force_by_pair {
            row.fill(0.0);
        }
        for f in &mut self.object_force {
            *f = Vector3::zeros();
        }
        for (k, p) in self.pairs.iter_mut().enumerate() {
            let o = &observed.pairs[k];
            p.arm_q.clone_from(&o.arm_q);
            p.hand.motor.clone_from(&o.hand_motor);
            p.hand.link.clone_from(&o.hand_link);
            p.hand.servo_torque.clone_from(&o.hand_torque);
            p.hand_commanded = false;
            Self::update_kinematics(&self.arm_tree, &self.hand_tree, self.flange, p);
        }
        let n_caps = self.capsules.len();
        for o in &observed.objects {
            for (k, links) in o.hand_links.iter().enumerate() {
                for (l, &f) in links.iter().enumerate() {
                    // A link's force goes to its first capsule (finger forces sum them).
                    if f != 0.0
                        && let Some(ci) = self.capsules.iter().position(|c| c.link == Some(l))
                    {
                        self.capsule_force[k * n_caps + ci] += f;
                    }
                }
            }
        }
        for (obj, o) in self.objects.iter_mut().zip(&observed.objects) {
            obj.vel = (o.pose.pos - obj.pose.pos) / period;
            obj.pose = o.pose;
            obj.normal_force = o.hand.iter().map(|h| h.1).sum();
            obj.peak_force = obj.peak_force.max(obj.normal_force);
            obj.contacts = o.hand.iter().map(|h| h.0).sum();
            obj.table_force = o.table_force;
            let holder = o
                .hand
                .iter()
                .enumerate()
                .filter(|(_, h)| h.0 > 0)
                .max_by(|a, b| a.1.1.total_cmp(&b.1.1))
                .map(|(k, _)| k);
            let lifted = obj.lift() > 1e-3;
            let was_held = obj.held_by.is_some();
            obj.held_by = holder.filter(|_| lifted && o.table_force == 0.0);
            obj.support = match (obj.held_by, obj.support) {
                (Some(k), Support::Held { pair, rel, .. }) if pair == k => {
                    // Where the palm would have carried the object, less where it is: how far
                    // it slid down in the hand.
                    let carried = self.pairs[k].palm.compose(&rel);
                    obj.slip = obj.slip.max(carried.pos.z - obj.pose.pos.z);
                    Support::Held {
                        pair,
                        rel,
                        slip_speed: 0.0,
                    }
                }
                (Some(k), _) => Support::Held {
                    pair: k,
                    rel: self.pairs[k].palm.inverse().compose(&obj.pose),
                    slip_speed: 0.0,
                },
                (None, _) if o.table_force > 0.0 => Support::Resting,
                (None, _) => Support::Falling { vz: obj.vel.z },
            };
            if let Some(_k) = obj.held_by {
                obj.max_lift = obj.max_lift.max(obj.lift());
            } else if was_held && obj.contacts == 0 && obj.max_lift > 0.01 && obj.lift() > 0.01 {
                obj.dropped = true;
            }
        }
        self.time += period;
        self.steps += 1;
    }

    /// Pick-ups, slip and drops, once per control period.
    fn update_holds(&mut self) {
        let period = 1.0 / self.config.rate_hz;
        for o in 0..self.objects.len() {
            let holder = self.force_by_pair[o]
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .filter(|(_, f)| **f > 0.0)
                .map(|(k, _)| k);
            let obj = &mut self.objects[o];
            let weight = obj.spec.mass * GRAVITY;
            let capacity = obj.spec.friction * obj.normal_force;
            let can_carry = obj.contacts >= 2 && capacity >= weight;
            let rest = obj.spec.rest_height();
            obj.support = match obj.support {
                Support::Resting => match holder {
                    Some(k) if can_carry => Support::Held {
                        pair: k,
                        rel: self.pairs[k].palm.inverse().compose(&obj.pose),
                        slip_speed: 0.0,
                    },
                    _ => Support::Resting,
                },
                Support::Held {
                    pair,
                    rel,
                    mut slip_speed,
                } => {
                    if obj.normal_force == 0.0 {
                        // Let go of more than 1 cm up, after a lift of more than 1 cm: a drop
                        // (a placement lets go just above the table).
                        if obj.max_lift > 0.01 && obj.lift() > 0.01 {
                            obj.dropped = true;
                        }
                        Support::Falling {
                            vz: obj.vel.z.min(0.0),
                        }
                    } else {
                        let palm = self.pairs[pair].palm;
                        let mut pose = palm.compose(&rel);
                        if can_carry {
                            slip_speed = 0.0;
                        } else {
                            slip_speed += (GRAVITY - capacity / obj.spec.mass).max(0.0) * period;
                            let d = slip_speed * period;
                            pose.pos.z -= d;
                            obj.slip += d;
                        }
                        if pose.pos.z <= rest {
                            pose.pos.z = rest;
                            obj.pose = pose;
                            if can_carry {
                                Support::Held {
                                    pair,
                                    rel: palm.inverse().compose(&pose),
                                    slip_speed: 0.0,
                                }
                            } else {
                                Support::Resting
                            }
                        } else {
                            obj.pose = pose;
                            Support::Held {
                                pair,
                                rel: palm.inverse().compose(&pose),
                                slip_speed,
                            }
                        }
                    }
                }
                falling => falling,
            };
            let lifted = obj.lift() > 1e-3;
            let held = matches!(obj.support, Support::Held { .. }) && lifted;
            if held {
                obj.max_lift = obj.max_lift.max(obj.lift());
            }
            obj.held_by = match obj.support {
                Support::Held { pair, .. } if held => Some(pair),
                _ => None,
            };
        }
    }

    /// Normal force (N) on each of pair `k`'s capsules from the objects at the last substep,
    /// in [`capsules`](Self::capsules) order (three per finger, thumb first, then the palm).
    pub fn capsule_forces(&self, k: usize) -> &[f64] {
        let n = self.capsules.len();
        &self.capsule_force[k * n..(k + 1) * n]
    }

    /// Normal force (N) on finger `f` (0 = thumb … 4 = little) of pair `k` from the objects.
    pub fn finger_force(&self, k: usize, f: usize) -> f64 {
        let n = self.capsules.len();
        self.capsules
            .iter()
            .enumerate()
            .filter(|(_, c)| {
                c.link
                    .is_some_and(|l| self.hand_tree.link_names()[l].starts_with(robots::FINGERS[f]))
            })
            .map(|(i, _)| self.capsule_force[k * n + i])
            .sum()
    }

    /// The net force of the hands on object `o` at the last substep (world frame, N).
    pub fn net_force(&self, o: usize) -> Vector3<f64> {
        self.object_force[o]
    }
}
