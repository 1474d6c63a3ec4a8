//! `nestdex skill-demos` ([`nestdex_sim::demo_set`]): the hand-skill demonstrations D_in of one
//! skill (paper Section 4.1.1),
//! synthesised in the simulator (`nestdex_sim::demos`: a contact-aware human demonstrator
//! retargeted onto the simulated hand) and written as a `nestdex-data` dataset that
//! `nestdex train-inner` reads.

use std::path::PathBuf;

use clap::Args;

use crate::choices::{HumanArgs, PlatformChoice, SkillChoice, name};
use nestdex_nn::CountProgress;
use nestdex_sim::demo_set::{DemoEngine, SkillDemosSpec, write_skill_demos};

use crate::{CliResult, Output};

/// Arguments of `nestdex skill-demos`.
#[derive(Args, Debug)]
pub struct SkillDemosArgs {
    /// The skill the human demonstrates: grasp or pinch.
    #[arg(long, value_enum)]
    skill: SkillChoice,
    /// Objects, comma-separated, used in turn (demo i uses object i mod count): any of
    /// scallion, bottle, radish, cup.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "scallion,bottle,radish,cup"
    )]
    objects: Vec<String>,
    /// Number of demonstrations (the paper records 10 per skill).
    #[arg(long, default_value_t = 10)]
    demos: usize,
    /// Seed of the demonstrators, their pace, the object placement and the read-out noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The dataset directory to create (it must not hold a dataset yet).
    #[arg(long)]
    out: PathBuf,
    /// The demonstrator's hand.
    #[command(flatten)]
    human: HumanArgs,
    /// Physics: `sim` or `mujoco` (MuJoCo, the hand placed as the MuJoCo platform's operator
    /// places it; a build with --features mujoco).
    #[arg(long, value_enum, default_value = "sim")]
    platform: PlatformChoice,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Runs `nestdex skill-demos`.
pub fn skill_demos_cmd(a: SkillDemosArgs) -> CliResult<Output> {
    let bar = CountProgress::new("skill-demos", a.demos as u64, !a.quiet);
    let r = write_skill_demos(
        &SkillDemosSpec {
            skill: name(&a.skill),
            objects: a.objects,
            demos: a.demos,
            seed: a.seed,
            out: a.out,
            human: nestdex_sim::platform::human_model(&a.human.model()),
            engine: DemoEngine::named(&name(&a.platform))?,
        },
        &mut |demo| bar.inc(demo.object.name()),
    )?;
    Ok(Output::of(&r))
}
