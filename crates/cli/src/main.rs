//! The `nestdex` command. Orchestration only: the algorithms live in the library crates.
//!
//! Every subcommand prints human-readable text by default and one JSON object with `--json`.
//! An error is one line `error: …` on standard error (and `{"error": "…"}` on standard output
//! under `--json`), with exit status 2 for a refused argument and 1 for a failure while
//! running.

mod choices;
mod collect;
mod demos;
mod embed;
mod experiment;
mod jerk;
mod learn;
mod pipeline;
mod retarget;
mod stats;
mod view;

use clap::{Parser, Subcommand};

/// NestDex: nested policy learning with copilot-assisted teleoperation for dexterous manipulation.
#[derive(Parser, Debug)]
#[command(name = "nestdex", version, about, propagate_version = true)]
struct Cli {
    /// Print one JSON object instead of text (for scripts).
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Statistical tests of the paper's evaluation (two-sided).
    #[command(subcommand)]
    Stats(stats::StatsCommand),
    /// P95 absolute joint jerk of a recorded trajectory (Savitzky–Golay third derivative).
    Jerk(jerk::JerkArgs),
    /// Retarget a recorded human landmark sequence onto a robot hand (Eq. 3).
    Retarget(retarget::RetargetArgs),
    /// Synthesise human hand-skill demonstrations on the simulator (D_in: measured q, effort).
    SkillDemos(demos::SkillDemosArgs),
    /// Embed one image with a DINOv3 checkpoint (config.json + model.safetensors).
    Embed(embed::EmbedArgs),
    /// Train one inner (proprioceptive) policy on a skill's demonstrations.
    TrainInner(learn::TrainInnerArgs),
    /// Train the hand-action VAE on a dataset's hand commands.
    TrainHvae(learn::TrainHvaeArgs),
    /// Train the outer (visuomotor) policy, on hand commands or H-VAE latents.
    TrainOuter(learn::TrainOuterArgs),
    /// Collect complete-task demonstrations with the copilot (scripted operator on a platform).
    Collect(collect::CollectArgs),
    /// Run a trained outer policy alone on a platform.
    Rollout(collect::RolloutArgs),
    /// Inspect a dataset.
    #[command(subcommand)]
    Dataset(learn::DatasetCommand),
    /// Plot one recorded episode (positions, commands, efforts, clutch, execution index, skill changes).
    View(view::ViewArgs),
    /// Run everything on the simulator: skill demos → inner policies → copilot collection →
    /// H-VAE → outer policies → autonomous rollouts → the paper's experiments → a report.
    Pipeline(pipeline::PipelineArgs),
    /// One of the paper's experiments (Q1–Q6) on a pipeline run directory, or the report.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
}

pub use nestdex_paper::Output;

/// Why a subcommand failed: the library's errors, each with its exit status.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// The experiments' and commands' library.
    #[error(transparent)]
    Paper(#[from] nestdex_paper::Error),
    /// A task the simulator does not have.
    #[error(transparent)]
    UnknownTask(#[from] nestdex_sim::platform::UnknownTask),
    /// Skill demonstrations not written.
    #[error(transparent)]
    Demos(#[from] nestdex_sim::demo_set::DemoSetError),
}

impl CliError {
    /// 2 for a refused setting, 1 for a failure while running.
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Paper(e) => e.exit_code(),
            CliError::UnknownTask(_) => 2,
            CliError::Demos(e) if e.is_setting() => 2,
            CliError::Demos(_) => 1,
        }
    }
}

impl From<CliError> for nestdex_paper::Error {
    /// A subcommand's error as the library sees a stage's (its kind kept).
    fn from(e: CliError) -> Self {
        match e {
            CliError::Paper(e) => e,
            other if other.exit_code() == 2 => nestdex_paper::Error::Usage(other.to_string()),
            other => nestdex_paper::Error::Failed(other.to_string()),
        }
    }
}

/// `Result` of a subcommand.
pub type CliResult<T> = Result<T, CliError>;

/// A refused setting.
pub fn usage<T>(msg: impl Into<String>) -> CliResult<T> {
    Err(nestdex_paper::Error::Usage(msg.into()).into())
}

/// Runs the pipeline's and the diagnostics' stages as subcommands in this process, and prints
/// their progress lines on stderr.
pub struct InProcess;

impl nestdex_paper::CommandRunner for InProcess {
    fn run(&mut self, args: &[String]) -> nestdex_paper::Result<Output> {
        Ok(run_args(args)?)
    }
    fn note(&mut self, line: &str) {
        eprintln!("{line}");
    }
}

/// Runs one subcommand in this process.
fn dispatch(command: Command) -> CliResult<Output> {
    match command {
        Command::Stats(cmd) => stats::run(cmd),
        Command::Jerk(args) => jerk::run(args),
        Command::Retarget(args) => retarget::run(args),
        Command::TrainInner(args) => learn::train_inner_cmd(args),
        Command::TrainHvae(args) => learn::train_hvae_cmd(args),
        Command::TrainOuter(args) => learn::train_outer_cmd(args),
        Command::Dataset(cmd) => learn::dataset_cmd(cmd),
        Command::Collect(args) => collect::collect_cmd(args),
        Command::SkillDemos(args) => demos::skill_demos_cmd(args),
        Command::Embed(args) => embed::run(args),
        Command::Rollout(args) => collect::rollout_cmd(args),
        Command::View(args) => view::run(args),
        Command::Pipeline(args) => pipeline::run(args),
        Command::Experiment(cmd) => experiment::run(cmd),
    }
}

/// Runs `nestdex ARGS…` in this process (the pipeline's stages), returning what it produced.
pub fn run_args<S: AsRef<str>>(args: &[S]) -> CliResult<Output> {
    let argv = std::iter::once("nestdex").chain(args.iter().map(AsRef::as_ref));
    let cli = Cli::try_parse_from(argv).map_err(|e| {
        nestdex_paper::Error::Failed(format!("internal command line: {}", e.to_string().trim()))
    })?;
    dispatch(cli.command)
}

fn main() {
    let cli = Cli::parse();
    let trains = matches!(
        cli.command,
        Command::TrainInner(_)
            | Command::TrainHvae(_)
            | Command::TrainOuter(_)
            | Command::Pipeline(_)
            | Command::Experiment(_)
    );
    // Every command runs candle models or large buffers: freed buffers are kept for reuse
    // instead of being returned to the kernel and faulted in again (nestdex_nn::memory).
    nestdex_nn::reuse_freed_buffers();
    let runs = trains || matches!(cli.command, Command::Collect(_) | Command::Rollout(_));
    if runs && let Err(e) = nestdex_paper::interrupt::install() {
        eprintln!("warning: Ctrl-C cannot be handled cleanly here ({e})");
    }
    if trains && std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // Training is data-parallel over the cores (nestdex_act::train::run_monitored); candle's
        // own worker pool would compete with the shards (docs/benchmarks.md), so it is off.
        // SAFETY: no other thread exists yet, and candle reads the variable once, later.
        #[allow(unsafe_code)]
        unsafe {
            std::env::set_var("CANDLE_NUM_THREADS", "1")
        };
    }
    match dispatch(cli.command) {
        Ok(out) => {
            let text = if cli.json {
                out.json.to_string()
            } else {
                out.text
            };
            print_line(&text);
            if let Some(code) = nestdex_paper::interrupt::exit_code() {
                eprintln!("interrupted: saved what was complete");
                std::process::exit(code);
            }
        }
        Err(e) => {
            // One line, naming the problem; under --json also one JSON object on stdout.
            let msg = e.to_string().replace('\n', " ");
            if cli.json {
                print_line(&serde_json::json!({ "error": msg }).to_string());
            }
            eprintln!("error: {msg}");
            std::process::exit(nestdex_paper::interrupt::exit_code().unwrap_or(e.exit_code()));
        }
    }
}

/// Prints one result to stdout. A closed stdout (`nestdex … | head`) is a normal end, not a
/// panic: the reader has what it wanted.
fn print_line(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = writeln!(out, "{text}").and_then(|()| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing the result: {e}");
        std::process::exit(2);
    }
}
