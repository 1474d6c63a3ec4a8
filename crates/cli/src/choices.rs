//! The fixed sets of choices the command line takes, as clap `ValueEnum`s: clap refuses
//! anything else before a command runs (exit status 2, listing the possible values), and each
//! choice passes on to the library by its name.

use clap::ValueEnum;
use nestdex_select::{VlmConfig, VlmProtocol};

/// The name a choice is written with on the command line (what the library takes).
pub fn name<T: ValueEnum>(v: &T) -> String {
    v.to_possible_value()
        .map(|p| p.get_name().to_string())
        .unwrap_or_default()
}

/// `dataset import-lerobot --kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ImportKindChoice {
    /// Hand-skill demonstrations (train-inner).
    SkillDemos,
    /// Complete-task demonstrations (train-hvae, train-outer).
    TaskDemos,
}

/// `--platform`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PlatformChoice {
    /// The simulator.
    Sim,
    /// The simulator's tasks on MuJoCo physics (a build with --features mujoco).
    Mujoco,
    /// The kinematic stub.
    Stub,
}

/// `--hand`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum HandChoice {
    /// The copilot: the manifest's inner policies.
    Skills,
    /// The direct-retargeting baseline: the operator's own hand.
    Operator,
}

/// `--ensemble`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum EnsembleChoice {
    /// Temporal ensembling (Eq. 2).
    Temporal,
    /// The first action of each chunk.
    First,
}

/// `collect --selector`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SelectorChoice {
    /// The task's stage order (always right).
    Scripted,
    /// Nearest prototype among a collection's selection frames (`--prototypes`).
    Prototype,
    /// A vision-language model over HTTP (`--vlm-url`, `--vlm-model`, `--vlm-api`).
    Vlm,
}

/// `collect --vlm-api`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum VlmApiChoice {
    /// OpenAI-compatible chat completions (vLLM, llama.cpp, SGLang).
    Openai,
    /// Ollama's `/api/chat`.
    Ollama,
}

/// A vision-language model server (`collect --selector vlm`, `experiment q6`).
#[derive(clap::Args, Clone, Debug)]
pub struct VlmArgs {
    /// The vision-language model server's root URL (for example http://127.0.0.1:8000).
    #[arg(long, requires = "vlm_model")]
    pub vlm_url: Option<String>,
    /// The model name the server knows.
    #[arg(long, requires = "vlm_url")]
    pub vlm_model: Option<String>,
    /// The wire protocol.
    #[arg(long, value_enum, default_value = "openai")]
    pub vlm_api: VlmApiChoice,
}

impl VlmArgs {
    /// The server (a field not given is empty: the library's check names it).
    pub fn config(&self) -> VlmConfig {
        let api = match self.vlm_api {
            VlmApiChoice::Openai => VlmProtocol::OpenAi,
            VlmApiChoice::Ollama => VlmProtocol::Ollama,
        };
        let url = self.vlm_url.clone().unwrap_or_default();
        VlmConfig::new(api, url, self.vlm_model.clone().unwrap_or_default())
    }
}

/// `skill-demos --skill`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SkillChoice {
    /// The power grasp.
    Grasp,
    /// The pinch.
    Pinch,
}

/// `--preset`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PresetChoice {
    /// The paper's sizes.
    Paper,
    /// A small preset for CPUs.
    Small,
    /// The tiny preset of the pipeline and the tests.
    Tiny,
}

/// `embed --dtype`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DtypeChoice {
    /// 32-bit floats.
    F32,
    /// 16-bit floats (CUDA).
    F16,
    /// bfloat16 (CUDA).
    Bf16,
}

/// `train-outer --arm-actions`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ArmActionsChoice {
    /// The command sent (the paper's).
    Absolute,
    /// The command minus the measured arm position.
    Relative,
}

/// `train-outer --state-features`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum StateFeaturesChoice {
    /// Arm and hand joint positions.
    Positions,
    /// Everything but the arm efforts.
    NoArmEffort,
    /// Arm q, arm effort, hand q, hand effort.
    All,
    /// Arm q only.
    ArmPositions,
}

/// The simulated person's hand, the same for `skill-demos` and `collect --hand operator`.
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct HumanArgs {
    /// Finger wander of the simulated person (std. dev., fraction of the closure range).
    #[arg(long, default_value_t = 0.02)]
    hand_noise: f64,
    /// Whether the simulated person sees finger contact (on/off; 150–250 ms reaction time).
    #[arg(long, default_value = "on", action = clap::ArgAction::Set,
          value_parser = clap::builder::BoolishValueParser::new())]
    contact_cue: bool,
}

impl HumanArgs {
    /// The model the libraries take.
    pub fn model(&self) -> nestdex_paper::drive::OperatorModel {
        let (hand_noise, contact_cue) = (self.hand_noise, self.contact_cue);
        nestdex_paper::drive::OperatorModel {
            hand_noise,
            contact_cue,
        }
    }
}

// The unit test lives outside src/ (the binary's sources are argument parsing and printing).
#[cfg(test)]
#[path = "../tests/unit/choices.rs"]
mod tests;
