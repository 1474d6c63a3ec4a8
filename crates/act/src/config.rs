//! Model configurations and the named presets.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The transformer's shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TransformerConfig {
    /// Model width.
    pub d_model: usize,
    /// Attention heads.
    pub heads: usize,
    /// Feed-forward width.
    pub ff: usize,
    /// Encoder layers.
    pub encoder_layers: usize,
    /// Decoder layers (the paper's configuration, like the ACT reference, uses one).
    pub decoder_layers: usize,
}

impl TransformerConfig {
    /// Checks the shape.
    pub fn validate(&self) -> Result<()> {
        if self.d_model == 0
            || self.heads == 0
            || !self.d_model.is_multiple_of(self.heads)
            || !self.d_model.is_multiple_of(2)
        {
            return Err(Error::Config(format!(
                "d_model {} must be even and divisible by heads {}",
                self.d_model, self.heads
            )));
        }
        if self.ff == 0 || self.encoder_layers == 0 || self.decoder_layers == 0 {
            return Err(Error::Config(
                "ff, encoder_layers and decoder_layers must be ≥ 1".into(),
            ));
        }
        Ok(())
    }
}

/// Training hyper-parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Optimiser steps.
    pub steps: usize,
    /// Batch size.
    pub batch: usize,
    /// AdamW learning rate.
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Global gradient-norm clip.
    pub clip_norm: f64,
    /// Linear warm-up steps (then cosine decay to 10 %); 0 keeps the rate constant.
    pub warmup: usize,
    /// Seed for initialisation and batch sampling.
    pub seed: u64,
    /// Write a checkpoint every this many steps (0: only at the end).
    pub checkpoint_every: usize,
}

/// The most optimiser steps a run may ask for (far beyond any use; it bounds the memory the
/// loss history takes).
pub const MAX_STEPS: usize = 100_000_000;
/// The largest batch a run may ask for.
pub const MAX_BATCH: usize = 1 << 16;

impl TrainConfig {
    /// Checks every field, naming the first bad one: steps in 1..=[`MAX_STEPS`], batch in
    /// 1..=[`MAX_BATCH`], a finite positive learning rate, a finite non-negative weight decay
    /// and a finite positive clipping norm.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        if self.steps == 0 || self.steps > MAX_STEPS {
            return bad(format!(
                "steps = {}: must be between 1 and {MAX_STEPS}",
                self.steps
            ));
        }
        if self.batch == 0 || self.batch > MAX_BATCH {
            return bad(format!(
                "batch = {}: must be between 1 and {MAX_BATCH}",
                self.batch
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!(
                "lr = {}: must be a finite positive number",
                self.lr
            ));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad(format!(
                "weight_decay = {}: must be finite and ≥ 0",
                self.weight_decay
            ));
        }
        if !(self.clip_norm.is_finite() && self.clip_norm > 0.0) {
            return bad(format!(
                "clip_norm = {}: must be a finite positive number",
                self.clip_norm
            ));
        }
        Ok(())
    }
}

/// A named preset: the transformer shape and its training defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    /// The preset's name.
    pub name: String,
    /// Transformer shape.
    pub transformer: TransformerConfig,
    /// Inner-policy training defaults.
    pub inner_train: TrainConfig,
    /// Outer-policy training defaults.
    pub outer_train: TrainConfig,
}

fn train(steps: usize, batch: usize, lr: f64, warmup: usize) -> TrainConfig {
    TrainConfig {
        steps,
        batch,
        lr,
        weight_decay: 1e-4,
        clip_norm: 10.0,
        warmup,
        seed: 0,
        checkpoint_every: 0,
    }
}

impl Preset {
    /// The paper's: 4 encoder layers, 1 decoder layer, d_model 512, 8 heads, ff 3200; AdamW
    /// lr 1e-5; 20 000 inner steps at batch 256 and 50 000 outer steps at batch 8.
    pub fn paper() -> Self {
        Preset {
            name: "paper".into(),
            transformer: TransformerConfig {
                d_model: 512,
                heads: 8,
                ff: 3200,
                encoder_layers: 4,
                decoder_layers: 1,
            },
            inner_train: train(20_000, 256, 1e-5, 0),
            outer_train: train(50_000, 8, 1e-5, 0),
        }
    }

    /// A CPU preset: d_model 256, 8 heads, ff 1024, 4 + 1 layers.
    pub fn small() -> Self {
        Preset {
            name: "small".into(),
            transformer: TransformerConfig {
                d_model: 256,
                heads: 8,
                ff: 1024,
                encoder_layers: 4,
                decoder_layers: 1,
            },
            inner_train: train(3000, 64, 3e-4, 100),
            outer_train: train(3000, 16, 3e-4, 100),
        }
    }

    /// A tiny preset that trains in about a minute here: d_model 64, 4 heads, ff 256, 2 + 1
    /// layers (for the pipeline's quick mode and the tests).
    pub fn tiny() -> Self {
        Preset {
            name: "tiny".into(),
            transformer: TransformerConfig {
                d_model: 64,
                heads: 4,
                ff: 256,
                encoder_layers: 2,
                decoder_layers: 1,
            },
            inner_train: train(600, 32, 1e-3, 50),
            outer_train: train(600, 16, 1e-3, 50),
        }
    }

    /// The preset called `name` (`paper`, `small`, `tiny`).
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "small" => Ok(Self::small()),
            "tiny" => Ok(Self::tiny()),
            other => Err(Error::Config(format!(
                "unknown preset '{other}' (paper, small, tiny)"
            ))),
        }
    }
}

/// Shape of an inner (proprioceptive) policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InnerConfig {
    /// Transformer shape.
    pub transformer: TransformerConfig,
    /// History length h.
    pub history: usize,
    /// Chunk horizon H_in.
    pub horizon: usize,
    /// Hand joints (the state is [q, effort], 2·dof).
    pub dof: usize,
}

/// Shape of an outer (visuomotor) policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OuterConfig {
    /// Transformer shape.
    pub transformer: TransformerConfig,
    /// Chunk horizon H.
    pub horizon: usize,
    /// Arm–hand pairs.
    pub pairs: usize,
    /// State features per pair (7 arm q + 7 arm effort + 20 hand q + 20 hand effort = 54).
    pub state_dim: usize,
    /// Action features per pair (7 arm commands + hand latent or command).
    pub action_dim: usize,
    /// Image encoder (trained with the policy; unused when `frozen` is set).
    pub vision: nestdex_vision::ConvEncoderConfig,
    /// Cameras (one image per camera per sample).
    pub cameras: usize,
    /// A frozen, pretrained image encoder (DINOv3) whose cached tokens the policy reads instead
    /// of training its own; `None`: the conv encoder above.
    #[serde(default)]
    pub frozen: Option<FrozenEncoder>,
    /// How the arm part of each action row is expressed (checkpoints written before this field
    /// existed are absolute).
    #[serde(default)]
    pub arm_actions: ArmActions,
    /// Which robot-state features it reads (`state_dim` counts them; checkpoints written before
    /// this field existed read all).
    #[serde(default = "StateFeatures::legacy")]
    pub state_features: StateFeatures,
    /// Values of privileged scene state (an episode's `scene_state` metadata) appended to
    /// each pair's state after its robot-state features: an oracle policy; `state_dim`
    /// counts them. 0 (checkpoints written before this field existed): none.
    #[serde(default)]
    pub scene_state: usize,
}

/// How an outer policy expresses its arm commands.
///
/// The policy always *returns* absolute joint commands; this only changes what the network
/// learns to predict.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmActions {
    /// Row k is the arm command sent at t + 1 + k (the paper's, as in ACT).
    #[default]
    Absolute,
    /// Row k is that command minus the measured arm position at t: the chunk is a displacement
    /// from where the arm is, normalised by the spread of displacements (so slow approach
    /// motions are not drowned by the spread of absolute postures).
    Relative,
}

impl ArmActions {
    /// The name on the command line (`absolute`, `relative`).
    pub fn name(self) -> &'static str {
        match self {
            ArmActions::Absolute => "absolute",
            ArmActions::Relative => "relative",
        }
    }

    /// The variant called `name`.
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "absolute" => Ok(ArmActions::Absolute),
            "relative" => Ok(ArmActions::Relative),
            other => Err(Error::Config(format!(
                "unknown arm action representation '{other}' (absolute, relative)"
            ))),
        }
    }
}

/// Which of each pair's robot-state features the outer policy reads. The recorded state of a
/// pair is arm q, arm effort, hand q, hand effort (in that order); a policy reads a selection.
///
/// The default is [`Positions`](Self::Positions). Measured on the simulator
/// (`docs/benchmarks.md`): the demonstrations' arm efforts stay within ±1 N·m, while a policy's
/// first chunks move the arm harder and its efforts reach 10–33 N·m, tens of the
/// demonstrations' spreads; a policy reading them then acts on inputs it never saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateFeatures {
    /// All four (what checkpoints written before this field read: [`legacy`](Self::legacy)).
    All,
    /// Arm q, hand q and hand effort: the arm's effort is left out.
    NoArmEffort,
    /// Arm q and hand q only.
    #[default]
    Positions,
    /// Arm q only: the hand's measured positions are left out too, so the hand commands
    /// cannot follow the hand's own state back.
    ArmPositions,
}

impl StateFeatures {
    /// Every selection, in the order of [`name`](Self::name)'s list.
    pub const ALL: [StateFeatures; 4] = [
        StateFeatures::All,
        StateFeatures::NoArmEffort,
        StateFeatures::Positions,
        StateFeatures::ArmPositions,
    ];

    /// What a checkpoint written before the selection existed reads: [`All`](Self::All).
    pub fn legacy() -> Self {
        StateFeatures::All
    }

    /// The name on the command line (`all`, `no-arm-effort`, `positions`, `arm-positions`).
    pub fn name(self) -> &'static str {
        match self {
            StateFeatures::All => "all",
            StateFeatures::NoArmEffort => "no-arm-effort",
            StateFeatures::Positions => "positions",
            StateFeatures::ArmPositions => "arm-positions",
        }
    }

    /// The selection called `name`.
    pub fn named(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|f| f.name() == name)
            .ok_or_else(|| {
                Error::Config(format!(
                    "unknown state features '{name}' (all, no-arm-effort, positions, arm-positions)"
                ))
            })
    }

    /// The columns a policy reads from one pair's state `[arm q, arm effort, hand q, hand
    /// effort]` of an arm with `arm` and a hand with `hand` joints, in order.
    pub fn columns(self, arm: usize, hand: usize) -> Vec<usize> {
        let arm_q = 0..arm;
        let hand_q = 2 * arm..2 * arm + hand;
        let hand_effort = 2 * arm + hand..2 * (arm + hand);
        match self {
            StateFeatures::All => (0..2 * (arm + hand)).collect(),
            StateFeatures::NoArmEffort => arm_q.chain(hand_q).chain(hand_effort).collect(),
            StateFeatures::Positions => arm_q.chain(hand_q).collect(),
            StateFeatures::ArmPositions => arm_q.collect(),
        }
    }
}

/// The frozen image encoder an outer policy was trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrozenEncoder {
    /// The encoder's identity (`CacheableEncoder::identity`): the policy only runs with it.
    pub identity: String,
    /// Tokens per camera.
    pub tokens: usize,
    /// Token dimension.
    pub dim: usize,
}

#[cfg(test)]
mod tests {
    use super::StateFeatures;

    #[test]
    fn state_features_pick_their_columns_of_a_pair() {
        // arm 2, hand 3: [aq0 aq1 | ae0 ae1 | hq0 hq1 hq2 | he0 he1 he2].
        assert_eq!(
            StateFeatures::All.columns(2, 3),
            (0..10).collect::<Vec<_>>()
        );
        assert_eq!(
            StateFeatures::NoArmEffort.columns(2, 3),
            vec![0, 1, 4, 5, 6, 7, 8, 9]
        );
        assert_eq!(StateFeatures::Positions.columns(2, 3), vec![0, 1, 4, 5, 6]);
        assert_eq!(StateFeatures::ArmPositions.columns(2, 3), vec![0, 1]);
        for f in StateFeatures::ALL {
            assert_eq!(StateFeatures::named(f.name()).unwrap(), f);
        }
        let e = StateFeatures::named("efforts").unwrap_err().to_string();
        assert!(e.contains("no-arm-effort"), "{e}");
    }
}
