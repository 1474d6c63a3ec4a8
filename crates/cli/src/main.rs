//! The `nestdex` command. Orchestration only: the algorithms live in the library crates.
//!
//! Every subcommand prints human-readable text by default and one JSON object with `--json`.
//! An error is one line `error: …` on standard error (and `{"error": "…"}` on standard output
//! under `--json`), with exit status 2 for a refused argument and 1 for a failure while
//! running.

mod collect;
mod demos;
mod embed;
mod experiment;
mod interrupt;
mod jerk;
mod learn;
mod pipeline;
mod platform;
mod retarget;
mod stats;
mod table;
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

/// What a subcommand produced: text for people and a JSON value for scripts.
pub struct Output {
    text: String,
    json: serde_json::Value,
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
        CliError::Failed(format!("internal command line: {}", e.to_string().trim()))
    })?;
    dispatch(cli.command)
}

fn main() {
    let cli = Cli::parse();
    if matches!(
        cli.command,
        Command::Collect(_)
            | Command::Rollout(_)
            | Command::TrainInner(_)
            | Command::TrainHvae(_)
            | Command::TrainOuter(_)
            | Command::Pipeline(_)
            | Command::Experiment(_)
    ) && let Err(e) = interrupt::install()
    {
        eprintln!("warning: Ctrl-C cannot be handled cleanly here ({e})");
    }
    if matches!(
        cli.command,
        Command::TrainInner(_)
            | Command::TrainHvae(_)
            | Command::TrainOuter(_)
            | Command::Pipeline(_)
            | Command::Experiment(_)
    ) && std::env::var_os("CANDLE_NUM_THREADS").is_none()
    {
        // Training is data-parallel over the cores (nestdex_act::train::run_monitored): candle's
        // own element-wise worker pool would compete with the shards for them (measured in
        // docs/benchmarks.md), so its kernels run on the calling thread.
        // SAFETY: no other thread exists yet, and candle reads the variable once, later.
        #[allow(unsafe_code)]
        unsafe {
            std::env::set_var("CANDLE_NUM_THREADS", "1")
        };
    }
    let result = dispatch(cli.command);
    match result {
        Ok(out) => {
            let text = if cli.json {
                out.json.to_string()
            } else {
                out.text
            };
            print_line(&text);
            if let Some(code) = interrupt::exit_code() {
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
            std::process::exit(interrupt::exit_code().unwrap_or(e.exit_code()));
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

/// Errors of the command line, each one line. [`CliError::Usage`] (a refused argument) exits
/// with status 2, everything else (a failure while running) with 1.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// An argument the command refuses (a value out of range, an unknown name, options that
    /// do not go together): exit status 2.
    #[error("{0}")]
    Usage(String),
    /// A failure while running (a missing or bad file, a device, training): exit status 1.
    #[error("{0}")]
    Failed(String),
    /// A figure could not be drawn or written.
    #[error(transparent)]
    Plot(#[from] nestdex_plot::PlotError),
    /// An evaluation measurement refused its input.
    #[error(transparent)]
    Eval(#[from] nestdex_eval::Error),
    /// A collection or rollout stopped.
    #[error(transparent)]
    Run(#[from] nestdex_copilot::RunError),
    /// The fault specification of `--inject-faults` does not parse.
    #[error("--inject-faults: {0}")]
    FaultSpec(#[from] nestdex_hardware::inject::FaultSpecError),
    /// The simulator does not know the task.
    #[error(transparent)]
    UnknownTask(#[from] nestdex_sim::platform::UnknownTask),
}

impl CliError {
    /// The process exit status this error ends the command with.
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Usage(_)
            | CliError::FaultSpec(_)
            | CliError::UnknownTask(_)
            | CliError::Plot(nestdex_plot::PlotError::NoRerun { .. }) => 2,
            _ => 1,
        }
    }
}

/// `Result` of a subcommand.
pub type CliResult<T> = Result<T, CliError>;

/// A runtime failure ([`CliError::Failed`]) from a message.
pub fn fail<T>(msg: impl Into<String>) -> CliResult<T> {
    Err(CliError::Failed(msg.into()))
}

/// A refused argument ([`CliError::Usage`]) from a message.
pub fn usage<T>(msg: impl Into<String>) -> CliResult<T> {
    Err(CliError::Usage(msg.into()))
}
