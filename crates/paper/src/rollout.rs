//! Autonomous rollouts on any [`Platform`] (`nestdex rollout`): an outer policy (with its
//! H-VAE, and a frozen DINOv3 encoder if it was trained on one) or an open-loop replay of a
//! dataset's recorded commands, over [`nestdex_copilot::run_rollouts`].

use std::path::PathBuf;

use nestdex_act::OuterPolicy;
use nestdex_clutch::ReplayPolicy;
use nestdex_copilot::{
    Attempt, AutonomousConfig, Diagnosis, Platform, RolloutDriver, RunSpec, StopRule, Summary,
};
use nestdex_core::{ActionCodec, BoxError, ChunkPolicy, IdentityCodec};
use nestdex_data::{Dataset, Episode};
use nestdex_ensemble::EnsembleMode;
use nestdex_hvae::Hvae;
use serde::{Deserialize, Serialize};

use crate::drive::{Bar, RunOptions, open_or_create, parse_ensemble, run_error, run_spec};
use crate::{Error, Result, err, fail};

/// What a rollout (`nestdex rollout`) is asked for.
#[derive(Clone, Debug)]
pub struct RolloutSpec {
    /// The shared settings (`episodes` is the number of rollouts).
    pub common: RunOptions,
    /// Outer policy checkpoint directory (or `replay`).
    pub policy: Option<PathBuf>,
    /// H-VAE directory, when the policy predicts hand latents.
    pub hvae: Option<PathBuf>,
    /// `temporal` (Eq. 2) or `first`.
    pub ensemble: String,
    /// The DINOv3 checkpoint directory a policy trained on a frozen encoder needs.
    pub encoder: Option<PathBuf>,
    /// The encoder's input size (as in training).
    pub encoder_size: usize,
    /// Record the rollouts into this dataset directory.
    pub out: Option<PathBuf>,
    /// Instead of a policy: replay the commands a dataset's successful episodes sent, episode
    /// i on rollout scene i.
    pub replay: Option<PathBuf>,
    /// End each episode after at most this many steps (at most the task's limit).
    pub max_steps: Option<usize>,
}

/// Loads a frozen DINOv3 encoder (CPU, f32) with its preprocessing at `size`.
pub fn load_encoder(dir: &std::path::Path, size: usize) -> Result<nestdex_vision::Dinov3Encoder> {
    nestdex_vision::Dinov3Encoder::load(dir, &candle_core::Device::Cpu, candle_core::DType::F32)
        .and_then(|e| e.with_preprocess(nestdex_vision::Preprocess::new(size, size)))
        .map_err(err(format!("encoder {}", dir.display())))
}

/// What a rollout runs: an outer policy, or an open-loop replay of recorded commands.
pub enum RolloutPolicy {
    /// An outer policy.
    Outer(Box<OuterPolicy>),
    /// An open-loop replay.
    Replay(ReplayPolicy),
}

impl ChunkPolicy for RolloutPolicy {
    fn horizon(&self) -> usize {
        match self {
            RolloutPolicy::Outer(p) => p.horizon(),
            RolloutPolicy::Replay(p) => p.horizon(),
        }
    }
    fn action_dim(&self) -> usize {
        match self {
            RolloutPolicy::Outer(p) => p.action_dim(),
            RolloutPolicy::Replay(p) => p.action_dim(),
        }
    }
    fn predict(
        &mut self,
        obs: &nestdex_core::Observation<'_>,
        out: &mut nestdex_core::ActionChunk,
    ) -> nestdex_core::Result<()> {
        match self {
            RolloutPolicy::Outer(p) => p.predict(obs, out),
            RolloutPolicy::Replay(p) => p.predict(obs, out),
        }
    }
    fn reset(&mut self) {
        match self {
            RolloutPolicy::Outer(p) => p.reset(),
            RolloutPolicy::Replay(p) => p.reset(),
        }
    }
}

/// The sent commands of `ep` as replay rows (per pair: arm, hand), the first row doubled so
/// that the chunk made at step k starts with the command recorded at step k.
fn command_rows(ep: &Episode, i: usize) -> Result<Vec<Vec<f64>>> {
    let mut rows = Vec::with_capacity(ep.len() + 1);
    for t in 0..ep.len() {
        let mut row = Vec::new();
        for (k, p) in ep.pairs.iter().enumerate() {
            let (Some(arm), Some(hand)) = (&p.arm_command, &p.hand_command) else {
                return fail(format!(
                    "replay episode {i}: pair {k} has no arm or hand commands"
                ));
            };
            row.extend_from_slice(arm.row(t));
            row.extend_from_slice(hand.row(t));
        }
        if t == 0 {
            rows.push(row.clone());
        }
        rows.push(row);
    }
    Ok(rows)
}

/// What `nestdex rollout` hands the library's loop: the policy (loaded once and handed back
/// after each rollout) or the replays, the codecs, and the dataset the rollouts go to.
struct Roller<'a> {
    a: &'a RolloutSpec,
    task: String,
    device: candle_core::Device,
    mode: EnsembleMode,
    slot: Option<OuterPolicy>,
    replays: Vec<Vec<Vec<f64>>>,
    ds: Option<Dataset>,
    bar: Bar,
    successes: usize,
}

impl RolloutDriver for Roller<'_> {
    type Policy = RolloutPolicy;

    fn policy(
        &mut self,
        e: usize,
        pairs: &[(usize, usize)],
    ) -> std::result::Result<(RolloutPolicy, EnsembleMode), BoxError> {
        let (policy, latent, mode) = match self.slot.take() {
            Some(p) => {
                let ck = p.checkpoint();
                if pairs.len() != ck.model.pairs {
                    return Err(Box::new(Error::Failed(format!(
                        "the policy drives {} pair(s), task '{}' has {}",
                        ck.model.pairs,
                        self.task,
                        pairs.len()
                    ))));
                }
                let l = ck.hand_latent_dim;
                (RolloutPolicy::Outer(Box::new(p)), l, self.mode)
            }
            None if !self.replays.is_empty() => {
                let rows = &self.replays[e];
                let want: usize = pairs.iter().map(|(a, h)| a + h).sum();
                if rows[0].len() != want {
                    return Err(Box::new(Error::Failed(format!(
                        "--replay: episodes hold {}-D commands, the task's pairs take {want}",
                        rows[0].len()
                    ))));
                }
                let p = ReplayPolicy::new(rows, 1).map_err(err(format!("replay {e}")))?;
                (RolloutPolicy::Replay(p), None, EnsembleMode::FirstAction)
            }
            None => {
                return Err(Box::new(Error::Failed(
                    "internal: the outer policy was not handed back after an episode".into(),
                )));
            }
        };
        if latent.is_some() != self.a.hvae.is_some() {
            return Err(Box::new(Error::Usage(match latent {
                Some(l) => format!(
                    "the policy predicts {l}-D hand latents: give the H-VAE it was trained with (--hvae DIR)"
                ),
                None => "the policy predicts hand commands, not latents: drop --hvae".into(),
            })));
        }
        Ok((policy, mode))
    }

    fn codec(
        &mut self,
        _pair: usize,
        hand_dof: usize,
    ) -> std::result::Result<Box<dyn ActionCodec>, BoxError> {
        Ok(match &self.a.hvae {
            Some(dir) => Box::new(
                Hvae::load(dir, &self.device).map_err(err(format!("H-VAE {}", dir.display())))?,
            ),
            None => Box::new(IdentityCodec::new(hand_dof)),
        })
    }

    fn scene_state(&mut self, e: usize, state: &[f64]) -> std::result::Result<(), BoxError> {
        // Only an oracle policy reads the platform's privileged scene state.
        if let Some(p) = self.slot.as_mut()
            && p.scene_state_dim() > 0
        {
            p.set_scene_state(Some(state))
                .map_err(err(format!("rollout {e}: the platform's scene state")))?;
        }
        Ok(())
    }

    fn give_back(&mut self, policy: RolloutPolicy) {
        if let RolloutPolicy::Outer(p) = policy {
            self.slot = Some(*p);
        }
    }

    fn episode(
        &mut self,
        _e: usize,
        recording: Option<Episode>,
        attempt: &Attempt,
    ) -> std::result::Result<(), BoxError> {
        if let (Some(ds), Some(ep)) = (self.ds.as_mut(), recording) {
            ds.append(&ep).map_err(err("recording a rollout".into()))?;
        }
        self.successes += usize::from(attempt.success());
        self.bar.episode(self.successes);
        Ok(())
    }
}

/// Runs `a.common.episodes` rollouts on `platform`, recording them into `a.out` if given.
pub fn roll_out<P: Platform>(mut platform: P, a: RolloutSpec) -> Result<RolledOut> {
    let device = nestdex_nn::parse_device(&a.common.device)
        .map_err(|e| Error::Usage(format!("--device: {e}")))?;
    let mode = parse_ensemble(&a.ensemble)?;
    let description = platform.description();
    let ds = match &a.out {
        Some(dir) => Some(open_or_create(dir, description.clone())?),
        None => None,
    };
    // Loaded once (with its encoder, if any) and handed from episode to episode: the runner
    // resets the policy and the ensembler at the start of each.
    let slot = match (&a.policy, &a.replay) {
        (Some(policy), None) => Some(
            match &a.encoder {
                None => OuterPolicy::load(policy, &device),
                Some(dir) => OuterPolicy::load_with_encoder(
                    policy,
                    &device,
                    Box::new(load_encoder(dir, a.encoder_size)?),
                ),
            }
            .map_err(err(format!("outer policy {}", policy.display())))?,
        ),
        _ => None,
    };
    let replays: Vec<Vec<Vec<f64>>> = match &a.replay {
        Some(dir) => {
            let ds = Dataset::open(dir).map_err(err(format!("dataset {}", dir.display())))?;
            let eps = ds
                .load_all()
                .map_err(err(format!("dataset {}", dir.display())))?;
            let ok: Vec<&Episode> = eps.iter().filter(|e| e.success != Some(false)).collect();
            if ok.len() < a.common.episodes {
                return fail(format!(
                    "--replay {}: {} successful episodes for {} rollouts",
                    dir.display(),
                    ok.len(),
                    a.common.episodes
                ));
            }
            ok.iter()
                .enumerate()
                .map(|(i, e)| command_rows(e, i))
                .collect::<Result<_>>()?
        }
        None => Vec::new(),
    };
    let mut roller = Roller {
        a: &a,
        task: platform.task().to_string(),
        device,
        mode,
        slot,
        replays,
        ds,
        bar: Bar::new("rollout", a.common.episodes, !a.common.quiet),
        successes: 0,
    };
    let spec = RunSpec {
        max_steps: a.max_steps,
        ..run_spec(&a.common, StopRule::attempts(a.common.episodes))
    };
    let results = nestdex_copilot::run_rollouts(
        &mut platform,
        &spec,
        &AutonomousConfig::default(),
        &mut roller,
    )
    .map_err(run_error)?;
    drop(roller);
    Ok(RolledOut {
        task: platform.task().to_string(),
        policy: a.policy.clone(),
        hvae: a.hvae.clone(),
        ensemble: a.ensemble.clone(),
        summary: Summary::new(&results),
        attempts: results
            .iter()
            .map(|a| RolloutOutcome {
                scene_seed: a.scene_seed,
                success: a.success(),
                duration_s: a.duration_s,
                diagnosis: a.diagnosis.clone(),
            })
            .collect(),
        out: a.out.clone(),
    })
}

/// One rollout: its scene, outcome, duration and the platform's diagnosis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutOutcome {
    /// The scene it played.
    pub scene_seed: u64,
    /// Whether the platform judged it successful.
    pub success: bool,
    /// Its duration (s).
    pub duration_s: f64,
    /// What the platform measured of the objects (how a failure failed).
    pub diagnosis: Option<Diagnosis>,
}

/// Autonomous rollouts ([`roll_out`]).
#[derive(Clone, Debug, Serialize)]
pub struct RolledOut {
    /// The platform's task.
    pub task: String,
    /// The outer policy (none for a replay).
    pub policy: Option<PathBuf>,
    /// Its H-VAE.
    pub hvae: Option<PathBuf>,
    /// `temporal` or `first`.
    pub ensemble: String,
    /// Successes, failures and faults.
    pub summary: Summary,
    /// Each rollout, in order.
    pub attempts: Vec<RolloutOutcome>,
    /// The dataset they were recorded into.
    pub out: Option<PathBuf>,
}

impl std::fmt::Display for RolledOut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.summary.line("rollout"))?;
        if let Some(dir) = &self.out {
            write!(f, "\nwrote {}", dir.display())?;
        }
        Ok(())
    }
}
