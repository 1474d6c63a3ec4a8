//! A running MuJoCo model of a [`SceneSpec`]: commands in, measured positions, efforts and
//! object poses out, one control period per [`MjWorld::step`].

use std::sync::Arc;

pub use mujoco_rs;
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use nalgebra::{Matrix3, Vector3};
use nestdex_kinematics::KinematicTree;
use nestdex_kinematics::robots::HandCapsule;

use crate::error::{Error, Result};
use crate::scene::{Placement, SceneSpec, motor_name, object_body, pair_prefix, write_mjcf};

/// Where one pair's quantities live in the model.
#[derive(Clone, Debug)]
struct PairIndex {
    arm_act: Vec<usize>,
    arm_qadr: Vec<usize>,
    /// Control addresses (`ctrl` indices) of the arm's and the hand's actuators.
    hand_act: Vec<usize>,
    hand_out: Vec<usize>,
    hand_actadr: Vec<i32>,
    motor_qadr: Vec<usize>,
    link_qadr: Vec<usize>,
    palm_body: usize,
    hand_geoms: Vec<usize>,
    /// The hand tree's link index of each of `hand_geoms` (`None` for a geom on a body that is
    /// no link of the tree).
    hand_geom_link: Vec<Option<usize>>,
}

/// Where one object lives in the model.
#[derive(Clone, Debug)]
struct ObjectIndex {
    body: usize,
    geom: usize,
}

/// A compiled scene and its state.
pub struct MjWorld {
    data: MjData<Arc<MjModel>>,
    mjcf: String,
    substeps: usize,
    pairs: Vec<PairIndex>,
    objects: Vec<ObjectIndex>,
    table: Option<usize>,
    steps: u64,
}

fn id(model: &MjModel, kind: MjtObjBase, what: &'static str, name: &str) -> Result<usize> {
    model.name_to_id(kind, name).ok_or_else(|| Error::Missing {
        kind: what,
        name: name.to_string(),
    })
}

impl MjWorld {
    /// Writes `spec` as MJCF ([`write_mjcf`]), compiles it and puts every pair at its initial
    /// joints, motors on their links and command filters at rest. One [`MjWorld::step`] runs
    /// `substeps` physics steps of `spec.timestep`.
    pub fn new(
        spec: &SceneSpec,
        arm: &KinematicTree,
        hand: &KinematicTree,
        capsules: &[HandCapsule],
        substeps: usize,
    ) -> Result<Self> {
        if substeps == 0 {
            return Err(Error::Scene(
                "a control period needs at least one substep".into(),
            ));
        }
        let mjcf = write_mjcf(spec, arm, hand, capsules)?;
        let model = MjModel::from_xml_string(&mjcf).map_err(|e| Error::Compile(e.to_string()))?;
        let model = Arc::new(model);
        let mut pairs = Vec::new();
        for k in 0..spec.pairs.len() {
            let prefix = pair_prefix(k);
            let mut p = PairIndex {
                arm_act: Vec::new(),
                arm_qadr: Vec::new(),
                hand_act: Vec::new(),
                hand_out: Vec::new(),
                hand_actadr: Vec::new(),
                motor_qadr: Vec::new(),
                link_qadr: Vec::new(),
                palm_body: id(
                    &model,
                    MjtObjBase::mjOBJ_BODY,
                    "body",
                    &format!("{prefix}{}", hand.link_names()[hand.root()]),
                )?,
                hand_geoms: Vec::new(),
                hand_geom_link: Vec::new(),
            };
            let qadr = |name: &str| -> Result<usize> {
                let j = id(&model, MjtObjBase::mjOBJ_JOINT, "joint", name)?;
                Ok(model.jnt_qposadr()[j] as usize)
            };
            for name in arm.dof_names() {
                let full = format!("{prefix}{name}");
                p.arm_qadr.push(qadr(&full)?);
                let a = id(&model, MjtObjBase::mjOBJ_ACTUATOR, "actuator", &full)?;
                p.arm_act.push(model.actuator_ctrladr()[a] as usize);
            }
            for name in hand.dof_names() {
                let motor = motor_name(&prefix, name);
                p.link_qadr.push(qadr(&format!("{prefix}{name}"))?);
                p.motor_qadr.push(qadr(&motor)?);
                let a = id(&model, MjtObjBase::mjOBJ_ACTUATOR, "actuator", &motor)?;
                p.hand_act.push(model.actuator_ctrladr()[a] as usize);
                p.hand_out.push(model.actuator_outadr()[a] as usize);
                p.hand_actadr.push(model.actuator_actadr()[a]);
            }
            pairs.push(p);
        }
        // Every geom on a hand body (the palm's subtree) belongs to that pair's hand.
        let body_parent = model.body_parentid();
        let in_subtree = |mut b: usize, root: usize| loop {
            if b == root {
                return true;
            }
            if b == 0 {
                return false;
            }
            b = body_parent[b] as usize;
        };
        let link_body: Vec<Vec<Option<usize>>> = (0..pairs.len())
            .map(|k| {
                let prefix = pair_prefix(k);
                hand.link_names()
                    .iter()
                    .map(|l| model.name_to_id(MjtObjBase::mjOBJ_BODY, &format!("{prefix}{l}")))
                    .collect()
            })
            .collect();
        for (p, links) in pairs.iter_mut().zip(&link_body) {
            p.hand_geoms = (0..model.ngeom() as usize)
                .filter(|&g| in_subtree(model.geom_bodyid()[g] as usize, p.palm_body))
                .collect();
            p.hand_geom_link = p
                .hand_geoms
                .iter()
                .map(|&g| {
                    let body = model.geom_bodyid()[g] as usize;
                    links.iter().position(|&b| b == Some(body))
                })
                .collect();
        }
        let mut objects = Vec::new();
        for o in &spec.objects {
            let name = object_body(&o.name);
            objects.push(ObjectIndex {
                body: id(&model, MjtObjBase::mjOBJ_BODY, "body", &name)?,
                geom: id(&model, MjtObjBase::mjOBJ_GEOM, "geom", &name)?,
            });
        }
        let table = model.name_to_id(MjtObjBase::mjOBJ_GEOM, "table");
        let mut data = MjData::new(Arc::clone(&model));
        for (p, init) in pairs.iter().zip(&spec.pairs) {
            for (i, &adr) in p.arm_qadr.iter().enumerate() {
                data.qpos_mut()[adr] = init.arm_q[i];
                data.ctrl_mut()[p.arm_act[i]] = init.arm_q[i];
            }
            let limits = hand.limits();
            for (j, (&m, &l)) in p.motor_qadr.iter().zip(&p.link_qadr).enumerate() {
                let q = init.hand_q[j].clamp(limits[j].0, limits[j].1);
                data.qpos_mut()[m] = q;
                data.qpos_mut()[l] = q;
                data.ctrl_mut()[p.hand_act[j]] = q;
                let act = p.hand_actadr[j];
                if act >= 0 {
                    data.act_mut()[act as usize] = q;
                }
            }
        }
        data.forward();
        Ok(MjWorld {
            data,
            mjcf,
            substeps,
            pairs,
            objects,
            table,
            steps: 0,
        })
    }

    /// The MJCF document the model was compiled from.
    pub fn mjcf(&self) -> &str {
        &self.mjcf
    }

    /// The compiled model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The simulation state (for reading anything the accessors here do not).
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// The simulation state, mutably (for what the accessors here do not cover).
    pub fn data_mut(&mut self) -> &mut MjData<Arc<MjModel>> {
        &mut self.data
    }

    /// The table's geom.
    pub(crate) fn table_geom(&self) -> Option<usize> {
        self.table
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// Control periods run.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Number of arm–hand pairs.
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// Number of objects.
    pub fn object_count(&self) -> usize {
        self.objects.len()
    }

    /// One control period: `substeps` physics steps. A non-finite state afterwards is an error
    /// (the state is left as it is).
    pub fn step(&mut self) -> Result<()> {
        for _ in 0..self.substeps {
            self.data.step();
        }
        self.steps += 1;
        if let Some(i) = self.data.qpos().iter().position(|v| !v.is_finite()) {
            return Err(Error::Diverged {
                time: self.data.time(),
                message: format!("qpos[{i}] is not finite"),
            });
        }
        Ok(())
    }

    fn pair(&self, k: usize) -> &PairIndex {
        &self.pairs[k]
    }

    /// Sets pair `k`'s arm joint targets (rad). A command of the wrong length or with a
    /// non-finite value is refused and changes nothing.
    pub fn command_arm(&mut self, k: usize, q: &[f64]) -> Result<()> {
        set_ctrl(&mut self.data, &self.pairs[k].arm_act, q, "arm")
    }

    /// Sets pair `k`'s hand joint targets (rad; MuJoCo clamps them to the joint ranges). A
    /// command of the wrong length or with a non-finite value is refused and changes nothing.
    pub fn command_hand(&mut self, k: usize, q: &[f64]) -> Result<()> {
        set_ctrl(&mut self.data, &self.pairs[k].hand_act, q, "hand")
    }

    /// Pair `k`'s number of arm joints.
    pub fn arm_dof(&self, k: usize) -> usize {
        self.pairs[k].arm_qadr.len()
    }

    /// Pair `k`'s number of hand joints.
    pub fn hand_dof(&self, k: usize) -> usize {
        self.pairs[k].motor_qadr.len()
    }

    /// Pair `k`'s arm joint positions.
    pub fn arm_positions(&self, k: usize, out: &mut [f64]) {
        let qpos = self.data.qpos();
        for (o, &a) in out.iter_mut().zip(&self.pair(k).arm_qadr) {
            *o = qpos[a];
        }
    }

    /// Pair `k`'s hand motor angles θ (the position read-out, as `nestdex-sim`'s encoder).
    pub fn hand_motor_positions(&self, k: usize, out: &mut [f64]) {
        let qpos = self.data.qpos();
        for (o, &a) in out.iter_mut().zip(&self.pair(k).motor_qadr) {
            *o = qpos[a];
        }
    }

    /// Pair `k`'s finger-link angles q (the posture the contacts see).
    pub fn hand_link_positions(&self, k: usize, out: &mut [f64]) {
        let qpos = self.data.qpos();
        for (o, &a) in out.iter_mut().zip(&self.pair(k).link_qadr) {
            *o = qpos[a];
        }
    }

    /// Pair `k`'s hand actuator forces τ_s (N·m; the effort read-out).
    pub fn hand_efforts(&self, k: usize, out: &mut [f64]) {
        let f = self.data.actuator_force();
        for (o, &a) in out.iter_mut().zip(&self.pair(k).hand_out) {
            *o = f[a];
        }
    }

    /// Pair `k`'s palm pose in the world.
    pub fn palm(&self, k: usize) -> Placement {
        body_pose(&self.data, self.pair(k).palm_body)
    }

    /// Object `i`'s pose in the world.
    pub fn object_pose(&self, i: usize) -> Placement {
        body_pose(&self.data, self.objects[i].body)
    }

    /// Each contact of object `i` with pair `k`'s hand: the slot of the hand geom in
    /// `hand_geoms` and the contact's normal force (N).
    fn hand_contacts_of(&self, k: usize, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let obj = self.objects[i].geom as i32;
        let hand = &self.pair(k).hand_geoms;
        self.data
            .contact()
            .iter()
            .enumerate()
            .filter_map(move |(c, contact)| {
                let (g1, g2) = (contact.geom[0], contact.geom[1]);
                let other = match (g1 == obj, g2 == obj) {
                    (true, _) => g2,
                    (_, true) => g1,
                    _ => return None,
                };
                let slot = hand
                    .iter()
                    .position(|&g| other >= 0 && g == other as usize)?;
                Some((slot, self.data.contact_force(c)[0].abs()))
            })
    }

    /// The normal forces (N) of object `i` on each link of pair `k`'s hand, by the hand
    /// tree's link index (`out` has one entry per link; links without contact get 0).
    ///
    /// # Panics
    /// If `out` is shorter than the hand's link count.
    pub fn hand_link_forces(&self, k: usize, i: usize, out: &mut [f64]) {
        out.fill(0.0);
        let links = &self.pair(k).hand_geom_link;
        for (slot, f) in self.hand_contacts_of(k, i) {
            if let Some(link) = links[slot] {
                out[link] += f;
            }
        }
    }

    /// Contacts between pair `k`'s hand and object `i`, and the sum of their normal forces (N).
    pub fn hand_object_contacts(&self, k: usize, i: usize) -> (usize, f64) {
        self.hand_contacts_of(k, i)
            .fold((0, 0.0), |(n, force), (_, f)| (n + 1, force + f))
    }
}

impl MjWorld {
    /// The table's normal force on object `i` (N; 0 when it does not touch the table).
    pub fn table_force(&self, i: usize) -> f64 {
        let (Some(table), obj) = (self.table, self.objects[i].geom as i32) else {
            return 0.0;
        };
        let table = table as i32;
        self.data
            .contact()
            .iter()
            .enumerate()
            .filter(|(_, c)| {
                (c.geom[0] == obj && c.geom[1] == table) || (c.geom[1] == obj && c.geom[0] == table)
            })
            .map(|(k, _)| self.data.contact_force(k)[0].abs())
            .sum()
    }
}

/// Writes `q` into the controls at `adr`, after checking its length and finiteness.
fn set_ctrl(data: &mut MjData<Arc<MjModel>>, adr: &[usize], q: &[f64], what: &str) -> Result<()> {
    if q.len() != adr.len() {
        return Err(Error::Command(format!(
            "{what} command of {} values for {} joints",
            q.len(),
            adr.len()
        )));
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(Error::Command(format!(
            "{what} joint {i}'s command is not finite"
        )));
    }
    let ctrl = data.ctrl_mut();
    for (&a, &v) in adr.iter().zip(q) {
        ctrl[a] = v;
    }
    Ok(())
}

fn body_pose(data: &MjData<Arc<MjModel>>, body: usize) -> Placement {
    let p = data.xpos()[body];
    let m = data.xmat()[body];
    Placement {
        rot: Matrix3::from_row_slice(&m),
        pos: Vector3::new(p[0], p[1], p[2]),
    }
}

/// A user's hand ([`crate::byo::PreparedHand`]) running alone, fixed where its document puts
/// it: one control period per [`MjHandModel::step`].
pub struct MjHandModel {
    data: MjData<Arc<MjModel>>,
    qadr: Vec<usize>,
    act: Vec<usize>,
    out: Vec<usize>,
    limits: Vec<(f64, f64)>,
    substeps: usize,
}

impl MjHandModel {
    /// Compiles `hand`; one control period is `period` seconds (a whole number of its time
    /// steps, at least one). The joints start at 0 clamped into their ranges, commanded there.
    pub fn new(hand: &crate::byo::PreparedHand, period: f64) -> Result<Self> {
        let substeps = (period / hand.timestep).round();
        if !(substeps >= 1.0 && substeps.is_finite()) {
            return Err(Error::Scene(format!(
                "a control period of {period} s holds no {} s physics step",
                hand.timestep
            )));
        }
        let model =
            MjModel::from_xml_string(&hand.mjcf).map_err(|e| Error::Compile(e.to_string()))?;
        let model = Arc::new(model);
        let mut qadr = Vec::new();
        let mut act = Vec::new();
        let mut out = Vec::new();
        let mut limits = Vec::new();
        for (j, a) in hand.joints.iter().zip(&hand.actuators) {
            let jid = id(&model, MjtObjBase::mjOBJ_JOINT, "joint", j)?;
            qadr.push(model.jnt_qposadr()[jid] as usize);
            let r = model.jnt_range()[jid];
            limits.push((r[0], r[1]));
            let aid = id(&model, MjtObjBase::mjOBJ_ACTUATOR, "actuator", a)?;
            act.push(model.actuator_ctrladr()[aid] as usize);
            out.push(model.actuator_outadr()[aid] as usize);
        }
        let mut data = MjData::new(Arc::clone(&model));
        for ((&q, &a), &(lo, hi)) in qadr.iter().zip(&act).zip(&limits) {
            let v = 0.0f64.clamp(lo, hi);
            data.qpos_mut()[q] = v;
            data.ctrl_mut()[a] = v;
        }
        data.forward();
        Ok(MjHandModel {
            data,
            qadr,
            act,
            out,
            limits,
            substeps: substeps as usize,
        })
    }

    /// The compiled model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The joints' ranges, in command order.
    pub fn limits(&self) -> &[(f64, f64)] {
        &self.limits
    }

    /// Contacts MuJoCo found at the last step (the hand's links touching each other).
    pub fn contact_count(&self) -> usize {
        self.data.ncon() as usize
    }

    /// Sets the joint targets (command order). A command of the wrong length or with a
    /// non-finite value is refused and changes nothing.
    pub fn command(&mut self, q: &[f64]) -> Result<()> {
        set_ctrl(&mut self.data, &self.act, q, "hand")
    }

    /// One control period; a non-finite state afterwards is an error.
    pub fn step(&mut self) -> Result<()> {
        for _ in 0..self.substeps {
            self.data.step();
        }
        if let Some(i) = self.data.qpos().iter().position(|v| !v.is_finite()) {
            return Err(Error::Diverged {
                time: self.data.time(),
                message: format!("qpos[{i}] is not finite"),
            });
        }
        Ok(())
    }

    /// Joint positions (command order).
    pub fn positions(&self, out: &mut [f64]) {
        let qpos = self.data.qpos();
        for (o, &a) in out.iter_mut().zip(&self.qadr) {
            *o = qpos[a];
        }
    }

    /// Actuator forces (command order; the effort read-out).
    pub fn efforts(&self, out: &mut [f64]) {
        let f = self.data.actuator_force();
        for (o, &a) in out.iter_mut().zip(&self.out) {
            *o = f[a];
        }
    }
}
