//! `seabo train` and `seabo eval`: flags mapped to a seabo-learn run request, and its report
//! printed.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{ArgMatches, Args, Command, FromArgMatches};
use seabo_learn::gym::init_embedded_python;
use seabo_learn::overlay::{self, Setting};
use seabo_learn::run::{DatasetRef, RunHooks, RunRecord, RunReport, RunSpec};

use crate::args::{add_option_flags, settings_given, D4rlArgs, ExpertArgs, OutputArgs};

/// The flags of `seabo train` that define a run, which --resume takes from its run.json instead.
const RUN_DEFINING: [&str; 8] =
    ["expert", "expert_episodes", "expert_ids", "expert_rule", "preset", "config", "env_id", "max_episode_steps"];

/// Arguments of `seabo train`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("expert", |a| a.help(
    "Train on SEABO rewards against this expert (a dataset id, a path, or \"self\" for the dataset's own best \
     episodes); without it, on the dataset's rewards (BC: none). DemoDICE learns from this expert's \
     demonstrations instead (required)"
)))]
pub struct TrainArgs {
    /// The dataset: a Minari id (under $MINARI_DATASETS_PATH), a dataset folder, or a D4RL .hdf5 file. Not needed with --resume.
    #[arg(required_unless_present = "resume", conflicts_with = "resume")]
    pub dataset: Option<String>,
    /// The expert of SEABO rewards (DemoDICE: of its demonstrations); without --expert, train on
    /// the dataset's rewards (BC: none).
    #[command(flatten)]
    pub expert: ExpertArgs,
    /// Run directory (run.json, metrics.jsonl, checkpoint.safetensors, learning_curve.png).
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the killed or stopped run in this directory (its run.json request is reused).
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = RUN_DEFINING)]
    pub resume: Option<PathBuf>,
    /// Learner preset of a task family, applied before --config and the flags (see below).
    #[arg(long, value_name = "NAME", help = preset_help())]
    pub preset: Option<String>,
    /// TOML file with any TrainConfig fields (applied after --preset, before the flags).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// A D4RL input's environment (also the evaluation env) and episode length.
    #[command(flatten)]
    pub d4rl: D4rlArgs,
    /// Do not evaluate in Gymnasium (no Python needed).
    #[arg(long)]
    pub no_eval: bool,
    /// Virtual environment with seabo, gymnasium and the env's simulator installed, which the embedded Python uses [default: $VIRTUAL_ENV].
    #[arg(long, value_name = "VENV")]
    pub python: Option<PathBuf>,
    /// The run's options and --set paths.
    #[command(flatten)]
    pub options: ConfigFlags,
    #[command(flatten)]
    pub output: OutputArgs,
}

fn preset_help() -> String {
    let list: Vec<String> = seabo_learn::presets::list().into_iter().map(|(n, d)| format!("{n} ({d})")).collect();
    format!("Learner preset of a task family, applied before --config and the flags: {}", list.join("; "))
}

/// The run options of [`seabo_learn::overlay::options`] as flags (help, type and default from
/// the schema), plus `--set PATH=VALUE`; what the user gave, in order.
#[derive(Debug, Clone, Default)]
pub struct ConfigFlags {
    /// The settings given.
    pub settings: Vec<Setting>,
}

impl Args for ConfigFlags {
    fn augment_args(cmd: Command) -> Command {
        add_option_flags(
            cmd,
            overlay::options().iter(),
            "Run options",
            "Set any config field by its dotted path, e.g. --set iql.max_weight=50 (see a run's run.json)",
        )
    }
    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}

impl FromArgMatches for ConfigFlags {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        Ok(Self { settings: settings_given(m, overlay::options().iter())? })
    }
    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

/// Arguments of `seabo eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A run directory made by `seabo train`.
    pub run_dir: PathBuf,
    /// Episodes to run (at least 1).
    #[arg(long, default_value_t = 10, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub episodes: usize,
    /// Seed of the first episode (episode i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Std of Gaussian noise added to every observation the policy sees.
    #[arg(long, default_value_t = 0.0)]
    pub obs_noise: f64,
    /// Episodes run in lockstep [default: all].
    #[arg(long)]
    pub lockstep: Option<usize>,
    /// Gymnasium id to evaluate in [default: the run's dataset env, from its env spec].
    #[arg(long)]
    pub env_id: Option<String>,
    /// Virtual environment for the embedded Python [default: $VIRTUAL_ENV].
    #[arg(long, value_name = "VENV")]
    pub python: Option<PathBuf>,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// The run spec of `seabo train`'s flags.
pub fn spec(a: &TrainArgs) -> RunSpec {
    RunSpec {
        dataset: DatasetRef {
            source: a.dataset.clone().unwrap_or_default(),
            env_id: a.d4rl.env_id.clone(),
            max_episode_steps: a.d4rl.max_episode_steps,
        },
        run_dir: a.out.clone().unwrap_or_default(),
        expert: a.expert.expert.clone(),
        expert_episodes: a.expert.expert_episodes,
        expert_ids: a.expert.expert_ids.clone(),
        expert_rule: a.expert.expert_rule,
        preset: a.preset.clone(),
        config_file: a.config.clone(),
        settings: a.options.settings.clone(),
        no_eval: a.no_eval,
    }
}

/// Trains (or resumes) a run as `seabo train` does, with progress bars unless quiet/JSON.
pub fn train(a: &TrainArgs) -> Result<RunReport> {
    let hooks = RunHooks::interruptible(!(a.output.quiet || a.output.json));
    let (req, resume) = match &a.resume {
        Some(dir) => {
            if let Some(s) = a.options.settings.first() {
                anyhow::bail!(
                    "--resume continues {} as its run.json records it; `{}` cannot change it: \
                     train into a new --out instead",
                    dir.display(),
                    s.key
                );
            }
            (seabo_learn::run::resume_request(dir)?, true)
        }
        None => (spec(a).resolve()?, false),
    };
    // evaluation and the TensorBoard / W&B loggers all run in the embedded Python
    if (req.evaluate && !a.no_eval) || req.config.tensorboard || req.config.wandb.is_some() {
        init_embedded_python(a.python.as_deref())?;
    }
    let req = seabo_learn::RunRequest { evaluate: req.evaluate && !a.no_eval, ..req };
    seabo_learn::run(&req, resume, &hooks).map_err(|e| {
        let interrupted = e.is_interrupted();
        let err = anyhow::Error::new(e);
        if interrupted {
            err.context(format!("continue with: seabo train --resume {}", req.run_dir.display()))
        } else {
            err
        }
    })
}

/// Runs `seabo train` and prints its summary.
pub fn run_train(a: &TrainArgs) -> Result<()> {
    let r = train(a)?;
    if a.output.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    let s = &r.summary;
    println!("{}: trained {} steps ({:.0} steps/s) into {}", s.label, r.steps, s.steps_per_second, r.run_dir.display());
    if let Some(e) = &s.last_eval {
        println!("evaluation at step {}: {}", e.step, describe(e));
    }
    if let Some(p) = &s.learning_curve {
        println!("learning curve: {}", p.display());
    }
    Ok(())
}

/// An evaluation in words: score (or return) with its spread, and the success rate.
pub fn describe(e: &seabo_learn::EvalRecord) -> String {
    let score = match e.normalized_mean {
        Some(n) => format!(
            "normalized score {n:.1} ± {:.1} (return {:.1} ± {:.1}, {} episodes)",
            e.normalized_std.unwrap_or(0.0),
            e.return_mean,
            e.return_std,
            e.episodes
        ),
        None => format!("return {:.1} ± {:.1} ({} episodes)", e.return_mean, e.return_std, e.episodes),
    };
    match e.success_rate {
        Some(s) => format!("{score}, success rate {:.0}%", 100.0 * s),
        None => score,
    }
}

/// Runs `seabo eval`.
pub fn run_eval(a: &EvalArgs) -> Result<()> {
    RunRecord::load(&a.run_dir)?; // a wrong directory is named before Python starts
    init_embedded_python(a.python.as_deref())?;
    let rec = seabo_learn::run::evaluate(&a.run_dir, a.episodes, a.seed, a.obs_noise, a.lockstep, a.env_id.as_deref())
        .with_context(|| format!("cannot evaluate {}", a.run_dir.display()))?;
    if a.output.json {
        println!("{}", serde_json::to_string(&rec)?);
    } else {
        println!("{} after {} steps: {}", a.run_dir.display(), rec.step, describe(&rec));
    }
    Ok(())
}
