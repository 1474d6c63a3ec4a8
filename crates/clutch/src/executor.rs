//! The clutch executor: Eq. 6–8, the trajectory buffer, reversal and reselection.

use nestdex_core::{
    ActionChunk, ChunkPolicy, ClutchReading, Ensembler, Error, ExecIndex, Observation, Progress,
    ProprioHistory, Result, SkillId, SkillSpec, check_finite, check_len,
};
use serde::{Deserialize, Serialize};

use crate::map::{ClutchMap, target_index};

/// Configuration of a clutch executor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExecutorConfig {
    /// Clutch endpoints (Eq. 6).
    pub clutch: ClutchMap,
    /// Reversal deadband in progress units, in [0, 1), default 0.
    ///
    /// After forward motion the index steps back only once the progress has fallen more than
    /// `deadband` below the progress of the current index (and symmetrically after backward
    /// motion), so clutch jitter of one index does not clear the ensembler every cycle. Motion in
    /// the direction already travelled is never delayed, so c_end still reaches T_max − 1.
    #[serde(default)]
    pub deadband: f64,
}

impl ExecutorConfig {
    /// A configuration with no deadband.
    pub fn new(clutch: ClutchMap) -> Self {
        ExecutorConfig {
            clutch,
            deadband: 0.0,
        }
    }

    fn validate(&self) -> Result<()> {
        if !(0.0..1.0).contains(&self.deadband) {
            return Err(Error::Config(format!(
                "clutch deadband must be in [0, 1) progress units (got {})",
                self.deadband
            )));
        }
        // Re-validate the endpoints (a deserialised map skips `ClutchMap::new`).
        ClutchMap::new(self.clutch.c_start(), self.clutch.c_end()).map(|_| ())
    }
}

/// One inner skill as the executor holds it: its description, its policy and its ensembler.
#[derive(Debug)]
pub struct SkillSlot<P, E> {
    /// Start posture, T_max, h, H_in, joint names.
    pub spec: SkillSpec,
    /// The inner policy (H_in × dof chunks).
    pub policy: P,
    /// The ensembler its chunks pass through.
    pub ensembler: E,
}

/// What happened in one control cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Event {
    /// r advanced by one: the policy was queried and the ensembled command executed.
    Forward,
    /// r went back by one: the preceding buffered command was executed.
    Backward,
    /// r = s_t: the current posture buffer\[r\] is held.
    Hold,
    /// Holding at r = 0 (after the arrival there has been reported).
    AtStart,
    /// Holding at r = T_max − 1 with the clutch asking for more.
    AtEnd,
    /// r = 0 was reached (by a full reversal, or at start-up): a new skill may be selected now.
    /// Reported once per arrival.
    Reselect,
    /// The clutch asks for forward motion but it is not allowed yet: fewer than h states have
    /// been observed, or forward motion is gated (for example while the hand moves to a new
    /// skill's start posture). The current posture is held.
    Waiting,
}

/// The result of one cycle.
#[derive(Clone, Copy, Debug)]
pub struct Step<'a> {
    /// The hand command to send (before the hardware guards).
    pub command: &'a [f64],
    /// What happened.
    pub event: Event,
    /// The current execution index r after this cycle.
    pub index: ExecIndex,
    /// The target index s_t of this cycle.
    pub target: ExecIndex,
    /// The skill progress p_t of this cycle.
    pub progress: Progress,
    /// Whether Eq. 6 clipped the clutch reading this cycle.
    pub clipped: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Direction {
    None,
    Forward,
    Backward,
}

/// Clutch-guided execution of inner policies (Section 4.2).
///
/// Each cycle, [`step`](Self::step) takes the clutch reading c_t and the measured hand state,
/// updates the proprioceptive history, and moves the current index r at most one step towards
/// s_t (Eq. 8):
///
/// * forward: query the active policy with the latest history, add the chunk to the skill's
///   ensembler, execute the next ensembled command and append it to the trajectory buffer;
/// * backward: execute buffer\[r − 1\] and drop buffer\[r\]; the ensembler is cleared, so no
///   prediction from the abandoned rollout reaches a command after forward motion resumes;
/// * no change: re-send buffer\[r\] (never the measured position, which would release a grasp).
///
/// A [live](ChunkPolicy::live) policy (an operator's own hand) is also queried on every cycle
/// that does not move forward, at the current index, and its chunk's first row replaces
/// buffer\[r\] before it is sent, so the command follows the live source while the index holds
/// or reverses (a failed query leaves the row as it was).
///
/// The buffer starts as \[start posture\], so `buffer_len() == index() + 1` always. Arrival at r = 0
/// (start-up or a full reversal) is reported once as [`Event::Reselect`]; only at r = 0 does
/// [`select`](Self::select) accept another skill, which clears the ensembler and starts a new
/// buffer. All buffers are allocated in `new`; a cycle allocates nothing as long as the policy
/// does not.
pub struct ClutchExecutor<P, E> {
    config: ExecutorConfig,
    slots: Vec<SkillSlot<P, E>>,
    active: usize,
    dof: usize,
    history: ProprioHistory,
    chunks: Vec<ActionChunk>,
    /// Trajectory buffer, (r + 1) rows of dof, row-major.
    buffer: Vec<f64>,
    index: usize,
    direction: Direction,
    reselect_pending: bool,
    forward_enabled: bool,
    policy_queries: u64,
}

impl<P, E> std::fmt::Debug for ClutchExecutor<P, E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClutchExecutor")
            .field("config", &self.config)
            .field(
                "skills",
                &self.slots.iter().map(|s| &s.spec.name).collect::<Vec<_>>(),
            )
            .field("active", &self.active)
            .field("index", &self.index)
            .field("buffer_len", &(self.buffer.len() / self.dof.max(1)))
            .field("history_len", &self.history.len())
            .finish()
    }
}

impl<P: ChunkPolicy, E: Ensembler> ClutchExecutor<P, E> {
    /// An executor over `slots` (at least one; all for the same hand), starting with skill
    /// `initial` at r = 0.
    ///
    /// Checks that every skill is valid, that all skills command the same number of joints, that
    /// each policy's horizon and action dimension match its skill and its ensembler, and that the
    /// history lengths agree.
    pub fn new(
        config: ExecutorConfig,
        slots: Vec<SkillSlot<P, E>>,
        initial: SkillId,
    ) -> Result<Self> {
        config.validate()?;
        let Some(first) = slots.first() else {
            return Err(Error::Config(
                "clutch executor needs at least one skill".into(),
            ));
        };
        let dof = first.spec.dof();
        let h = first.spec.history_len;
        let mut max_t = 0;
        for slot in &slots {
            let s = &slot.spec;
            s.validate()?;
            if s.dof() != dof {
                return Err(Error::Config(format!(
                    "skill '{}' commands {} joints, skill '{}' {}: all skills of one executor drive the same hand",
                    s.name,
                    s.dof(),
                    first.spec.name,
                    dof
                )));
            }
            if s.history_len != h {
                return Err(Error::Config(format!(
                    "skill '{}' has history length {}, skill '{}' {}: one executor keeps one history",
                    s.name, s.history_len, first.spec.name, h
                )));
            }
            if slot.policy.action_dim() != dof || slot.policy.horizon() != s.chunk_horizon {
                return Err(Error::Config(format!(
                    "skill '{}': policy predicts {}×{} chunks, the skill expects {}×{} (H_in × dof)",
                    s.name,
                    slot.policy.horizon(),
                    slot.policy.action_dim(),
                    s.chunk_horizon,
                    dof
                )));
            }
            if slot.ensembler.dim() != dof {
                return Err(Error::Config(format!(
                    "skill '{}': ensembler dimension {} differs from the hand's {} joints",
                    s.name,
                    slot.ensembler.dim(),
                    dof
                )));
            }
            max_t = max_t.max(s.t_max);
        }
        if initial.0 >= slots.len() {
            return Err(Error::Unknown {
                kind: "skill",
                name: format!("#{} (of {})", initial.0, slots.len()),
            });
        }
        let chunks = slots
            .iter()
            .map(|s| ActionChunk::zeros(s.spec.chunk_horizon, dof))
            .collect();
        let mut ex = ClutchExecutor {
            config,
            history: ProprioHistory::new(h, 2 * dof)?,
            slots,
            active: initial.0,
            dof,
            chunks,
            buffer: Vec::with_capacity(max_t * dof),
            index: 0,
            direction: Direction::None,
            reselect_pending: true,
            forward_enabled: true,
            policy_queries: 0,
        };
        ex.start_skill(initial.0);
        Ok(ex)
    }

    fn start_skill(&mut self, k: usize) {
        self.active = k;
        let slot = &mut self.slots[k];
        slot.ensembler.clear();
        slot.policy.reset();
        self.buffer.clear();
        self.buffer.extend_from_slice(&slot.spec.start_posture);
        self.index = 0;
        self.direction = Direction::None;
    }

    /// Returns to the state of a new executor for a new episode: empty history, skill
    /// `initial` at r = 0, a selection pending, forward execution enabled, the query count kept.
    pub fn reset(&mut self, initial: SkillId) -> Result<()> {
        if initial.0 >= self.slots.len() {
            return Err(Error::Unknown {
                kind: "skill",
                name: format!("#{} (of {})", initial.0, self.slots.len()),
            });
        }
        self.history.clear();
        self.start_skill(initial.0);
        self.reselect_pending = true;
        self.forward_enabled = true;
        Ok(())
    }

    /// Number of hand joints.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The configuration.
    pub fn config(&self) -> &ExecutorConfig {
        &self.config
    }

    /// The active skill.
    pub fn active_skill(&self) -> SkillId {
        SkillId(self.active)
    }

    /// The active skill's description.
    pub fn spec(&self) -> &SkillSpec {
        &self.slots[self.active].spec
    }

    /// Every skill's description, in [`SkillId`] order.
    pub fn specs(&self) -> impl ExactSizeIterator<Item = &SkillSpec> + '_ {
        self.slots.iter().map(|s| &s.spec)
    }

    /// The skill slots (for example to inspect a test policy).
    pub fn slots(&self) -> &[SkillSlot<P, E>] {
        &self.slots
    }

    /// The current execution index r.
    pub fn index(&self) -> ExecIndex {
        ExecIndex(self.index)
    }

    /// Rows in the trajectory buffer (always r + 1).
    pub fn buffer_len(&self) -> usize {
        self.buffer.len() / self.dof
    }

    /// Buffered command `i` (0 = the start posture).
    pub fn buffered(&self, i: usize) -> Option<&[f64]> {
        self.buffer.get(i * self.dof..(i + 1) * self.dof)
    }

    /// The posture held now: buffer\[r\].
    pub fn current_command(&self) -> &[f64] {
        &self.buffer[self.index * self.dof..(self.index + 1) * self.dof]
    }

    /// The proprioceptive history the policy sees.
    pub fn history(&self) -> &ProprioHistory {
        &self.history
    }

    /// Policy queries made so far (one per forward step).
    pub fn policy_queries(&self) -> u64 {
        self.policy_queries
    }

    /// True while r = 0, when [`select`](Self::select) is accepted.
    pub fn can_select(&self) -> bool {
        self.index == 0
    }

    /// Allows or blocks forward motion (blocked cycles hold and report [`Event::Waiting`]).
    pub fn set_forward_enabled(&mut self, enabled: bool) {
        self.forward_enabled = enabled;
    }

    /// Switches to skill `id`. Accepted only at r = 0; clears the ensembler and starts a new
    /// trajectory buffer at the skill's start posture. The proprioceptive history (measured
    /// states of the same hand) is kept.
    pub fn select(&mut self, id: SkillId) -> Result<()> {
        if id.0 >= self.slots.len() {
            return Err(Error::Unknown {
                kind: "skill",
                name: format!("#{} (of {})", id.0, self.slots.len()),
            });
        }
        if self.index != 0 {
            return Err(Error::State(format!(
                "a skill can be selected only at execution index 0 (now at {})",
                self.index
            )));
        }
        self.start_skill(id.0);
        self.reselect_pending = false;
        Ok(())
    }

    /// One control cycle: clutch reading and measured hand state in, hand command and event out.
    ///
    /// Bad input (a non-finite clutch reading, a wrong-length or non-finite state) is an error and
    /// changes nothing. A policy error or a non-finite chunk is an error that leaves r and the
    /// buffer unchanged (the caller holds [`current_command`](Self::current_command)).
    pub fn step(&mut self, clutch: ClutchReading, q: &[f64], effort: &[f64]) -> Result<Step<'_>> {
        let progress = self.config.clutch.progress(clutch)?;
        check_len("measured hand positions", q, self.dof)?;
        check_len("measured hand efforts", effort, self.dof)?;
        check_finite("measured hand positions", q)?;
        check_finite("measured hand efforts", effort)?;
        self.history.push_parts(&[q, effort])?;

        let t_max = self.slots[self.active].spec.t_max;
        let target = target_index(progress, t_max);
        let r = self.index;
        let db = self.config.deadband;
        let (wants_forward, wants_backward) = match self.direction {
            Direction::Forward if db > 0.0 => {
                let s_back = Progress::clipped(progress.get() + db).unwrap_or(progress);
                (target.0 > r, target_index(s_back, t_max).0 < r)
            }
            Direction::Backward if db > 0.0 => {
                let s_fwd = Progress::clipped(progress.get() - db).unwrap_or(progress);
                (target_index(s_fwd, t_max).0 > r, target.0 < r)
            }
            _ => (target.0 > r, target.0 < r),
        };

        let event = if self.reselect_pending {
            // The first cycle after start-up: report the arrival at r = 0 once and hold.
            self.reselect_pending = false;
            Event::Reselect
        } else if wants_backward {
            self.slots[self.active].ensembler.clear();
            self.buffer.truncate(r * self.dof);
            self.index = r - 1;
            self.direction = Direction::Backward;
            if self.index == 0 {
                Event::Reselect
            } else {
                Event::Backward
            }
        } else if wants_forward && (!self.history.is_full() || !self.forward_enabled) {
            Event::Waiting
        } else if wants_forward {
            self.forward()?;
            Event::Forward
        } else if r == 0 {
            Event::AtStart
        } else if r + 1 == t_max && target.0 + 1 == t_max {
            Event::AtEnd
        } else {
            Event::Hold
        };
        if event != Event::Forward && self.slots[self.active].policy.live() {
            self.requery()?;
        }
        Ok(Step {
            command: self.current_command(),
            event,
            index: ExecIndex(self.index),
            target,
            progress,
            clipped: self.config.clutch.clips(clutch),
        })
    }

    /// Queries the active policy at the current index into its chunk; returns the slot.
    fn query(&mut self) -> Result<usize> {
        let k = self.active;
        let obs = Observation::proprio(&self.history).at(ExecIndex(self.index));
        self.slots[k].policy.predict(&obs, &mut self.chunks[k])?;
        self.policy_queries += 1;
        Ok(k)
    }

    /// A live policy's command at the current index: its chunk's first row replaces the
    /// buffer's current row (r and the buffer's length unchanged).
    fn requery(&mut self) -> Result<()> {
        let k = self.query()?;
        let row = self.chunks[k].row(0);
        check_finite("live policy command", row)?;
        let start = self.index * self.dof;
        self.buffer[start..start + self.dof].copy_from_slice(row);
        Ok(())
    }

    fn forward(&mut self) -> Result<()> {
        let k = self.query()?;
        let slot = &mut self.slots[k];
        slot.ensembler.add(&self.chunks[k])?;
        let start = self.buffer.len();
        self.buffer.resize(start + self.dof, 0.0);
        if let Err(e) = slot.ensembler.next(&mut self.buffer[start..]) {
            self.buffer.truncate(start);
            return Err(e);
        }
        self.index += 1;
        self.direction = Direction::Forward;
        Ok(())
    }
}
