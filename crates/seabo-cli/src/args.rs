//! Argument groups shared by several subcommands.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Arg, ArgAction, ArgMatches, Args, Command, FromArgMatches};
use seabo_core::{OptionKind, OptionSpec, SeaboConfig, ValueType};
use seabo_data::{D4rlOptions, ExpertRule, ExpertSelect, ExpertSpec, KeyLeaves, LabellerSpec, Progress};
use seabo_learn::overlay::{self, Setting};

/// Flags for `options` ([`seabo_learn::overlay::options`]: help, type and default from the
/// schema), under `heading`, plus `--set PATH=VALUE` with `set_help`.
pub fn add_option_flags(
    mut cmd: Command,
    options: impl Iterator<Item = &'static OptionSpec>,
    heading: &'static str,
    set_help: &'static str,
) -> Command {
    for o in options {
        let mut arg = Arg::new(o.name).long(o.name.replace('_', "-")).help(overlay::help_text(o)).help_heading(heading);
        arg = match o.kind {
            OptionKind::Value(ValueType::Choice(words)) => {
                arg.value_name("NAME").ignore_case(true).value_parser(clap::builder::PossibleValuesParser::new(words))
            }
            OptionKind::Value(ty) => {
                arg.value_name("VALUE").allow_hyphen_values(true).value_parser(move |s: &str| check_text(ty, s))
            }
            OptionKind::Switch | OptionKind::NegatedSwitch => arg
                .value_name("BOOL")
                .num_args(0..=1)
                .default_missing_value("true")
                .value_parser(clap::value_parser!(bool)),
        };
        if o.name == "gradient_backend" {
            arg = arg.alias("iql-backend");
        }
        cmd = cmd.arg(arg);
    }
    cmd.arg(
        Arg::new("set")
            .long("set")
            .value_name("PATH=VALUE")
            .action(ArgAction::Append)
            .help(set_help)
            .help_heading(heading),
    )
}

/// `text` if it reads as a value of `ty`, else what is wrong with it (clap prints it).
fn check_text(ty: ValueType, text: &str) -> Result<String, String> {
    let ok = match ty {
        ValueType::Count => text.parse::<u64>().is_ok(),
        ValueType::OptionalCount => text == "none" || text.parse::<u64>().is_ok(),
        ValueType::Number => text.parse::<f64>().is_ok(),
        ValueType::Text | ValueType::TextOrList | ValueType::Choice(_) => true,
    };
    if ok {
        Ok(text.to_string())
    } else {
        Err(format!("expected {}", overlay::type_text(ty)))
    }
}

/// The settings given for `options`, in the options' order, then each `--set` in its order.
pub fn settings_given(
    m: &ArgMatches,
    options: impl Iterator<Item = &'static OptionSpec>,
) -> Result<Vec<Setting>, clap::Error> {
    let mut settings = Vec::new();
    for o in options {
        let value = match o.kind {
            OptionKind::Value(_) => m.get_one::<String>(o.name).map(|s| overlay::value_of(o, s)),
            _ => m.get_one::<bool>(o.name).map(|b| serde_json::Value::Bool(*b)),
        };
        if let Some(value) = value {
            settings.push(Setting { key: o.name.to_string(), value });
        }
    }
    for s in m.get_many::<String>("set").into_iter().flatten() {
        let (k, v) = s.split_once('=').ok_or_else(|| {
            clap::Error::raw(clap::error::ErrorKind::InvalidValue, format!("--set {s}: expected PATH=VALUE\n"))
        })?;
        settings.push(Setting { key: k.trim().to_string(), value: overlay::parse_value(v.trim()) });
    }
    Ok(settings)
}

/// The labelling flags of `seabo annotate` and `seabo info`: the labeller, each labeller's
/// options ([`seabo_learn::overlay::labelling_options`], the same flags as `seabo train`'s)
/// and `--set LABELLER.FIELD=VALUE`. A SEABO flag left out takes the value of the dataset
/// environment's spec (`envs/*.toml`, see `seabo envs`), else the paper's default.
#[derive(Debug, Clone, Default)]
pub struct LabellingFlags {
    /// The settings given, in order.
    pub settings: Vec<Setting>,
    /// Seed of a trained labeller (ORIL's discriminator).
    pub seed: u64,
}

const SEED_HELP: &str = "Seed of a trained labeller (oril's discriminator): the seed of `seabo train --seed` \
                         gives the rewards that run trains on";

impl Args for LabellingFlags {
    fn augment_args(cmd: Command) -> Command {
        let cmd = add_option_flags(
            cmd,
            overlay::labelling_options(),
            "Labelling",
            "A labeller setting by its path, LABELLER.FIELD=VALUE (repeatable; docs/labellers.md lists every \
             labeller's fields and defaults)",
        );
        cmd.arg(
            Arg::new("seed")
                .long("seed")
                .value_name("N")
                .value_parser(clap::value_parser!(u64))
                .default_value(seabo_learn::TrainConfig::default().seed.to_string())
                .help(SEED_HELP)
                .help_heading("Labelling"),
        )
    }
    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}

impl FromArgMatches for LabellingFlags {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let settings = settings_given(m, overlay::labelling_options())?;
        Ok(Self { settings, seed: m.get_one::<u64>("seed").copied().unwrap_or_default() })
    }
    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

impl LabellingFlags {
    /// The labeller (SEABO's fields over `base`, an env spec's config or the paper's; ORIL
    /// trained from `--seed`) and the key's observation leaves.
    pub fn labelling(&self, base: &SeaboConfig) -> anyhow::Result<(LabellerSpec, KeyLeaves)> {
        let (labeller, key_leaves) = overlay::merge_labelling(base, &self.settings)?;
        Ok((labeller.spec(self.seed)?, key_leaves))
    }
}

/// The `envs/*.toml` spec of the environment `dataset` was recorded in (its metadata's
/// `env_spec`, else `--env-id`), if seabo registers one: [`seabo_data::recorded_env_spec`].
pub fn env_spec_of(dataset: &str, d4rl: &D4rlArgs) -> Result<Option<seabo_envs::EnvSpec>> {
    Ok(seabo_data::recorded_env_spec(dataset, d4rl.env_id.as_deref())?)
}

/// Which expert episodes to search against.
#[derive(Debug, Clone, Args)]
pub struct ExpertArgs {
    /// Expert dataset (Minari id, path, or D4RL file), or "self" for the dataset's own best episodes
    /// [annotate's default: the dataset environment's expert dataset, see `seabo envs`].
    #[arg(long)]
    pub expert: Option<String>,
    /// Use the best N episodes (by return) of the expert [default: 1].
    #[arg(long, value_name = "N", conflicts_with = "expert_ids")]
    pub expert_episodes: Option<usize>,
    /// Use these expert episode ids, e.g. 0,5,7.
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub expert_ids: Option<Vec<usize>>,
    /// How the best episodes are ranked: return, or return-near-origin (return / (1e-4 +
    /// |(x, y)| of the episode's start), the SEABO and OTR authors' AntMaze rule) [default: the
    /// dataset environment's spec (return-near-origin for AntMaze, see `seabo envs`), else return].
    #[arg(long, value_name = "RULE", value_parser = parse_expert_rule, conflicts_with = "expert_ids")]
    pub expert_rule: Option<ExpertRule>,
}

fn parse_expert_rule(s: &str) -> Result<ExpertRule, String> {
    s.parse()
}

impl ExpertArgs {
    /// The expert spec, or `None` when no --expert was given.
    pub fn spec(&self) -> Result<Option<ExpertSpec>> {
        let Some(e) = &self.expert else {
            if self.expert_episodes.is_some() || self.expert_ids.is_some() || self.expert_rule.is_some() {
                bail!(
                    "--expert-episodes, --expert-ids and --expert-rule need --expert (a dataset id, a path, or \"self\")"
                );
            }
            return Ok(None);
        };
        let rule = self.expert_rule.unwrap_or_default();
        let select = ExpertSelect::from_flags(self.expert_ids.clone(), self.expert_episodes, rule);
        let dataset = if e == "self" { None } else { Some(e.clone()) };
        Ok(Some(ExpertSpec { dataset, select }))
    }

    /// These flags, or when `--expert` is missing the default expert dataset of the env spec
    /// (`expert_episodes` from the spec unless given); `None` when neither names one. The
    /// ranking rule is the spec's unless `--expert-rule` (or `--expert-ids`) is given.
    pub fn or_env_default(&self, env: Option<&seabo_envs::EnvSpec>) -> Option<ExpertArgs> {
        let expert_rule = self.expert_rule.or(env.filter(|_| self.expert_ids.is_none()).map(|e| e.expert_rule));
        if self.expert.is_some() {
            return Some(ExpertArgs { expert_rule, ..self.clone() });
        }
        let env = env?;
        // the dataset's own best episode(s) where the spec says so (AntMaze, Adroit: as the authors' code)
        let expert = if env.expert_from_dataset { "self".to_string() } else { env.expert_dataset.clone()? };
        Some(ExpertArgs {
            expert: Some(expert),
            expert_episodes: self.expert_episodes.or(self.expert_ids.is_none().then_some(env.expert_episodes)),
            expert_ids: self.expert_ids.clone(),
            expert_rule,
        })
    }
}

/// Options for D4RL HDF5 inputs.
#[derive(Debug, Clone, Args)]
pub struct D4rlArgs {
    /// Gymnasium id of a D4RL input's environment (e.g. Hopper-v5): sets env_spec (the env `seabo train` evaluates in) and reference scores.
    #[arg(long)]
    pub env_id: Option<String>,
    /// For D4RL files without `timeouts`: end episodes after this many steps.
    #[arg(long)]
    pub max_episode_steps: Option<usize>,
}

impl D4rlArgs {
    /// The reader options.
    pub fn options(&self) -> D4rlOptions {
        D4rlOptions { env_id: self.env_id.clone(), max_episode_steps: self.max_episode_steps }
    }
}

/// Output control.
#[derive(Debug, Clone, Args)]
pub struct OutputArgs {
    /// Print one JSON object on stdout instead of the human summary.
    #[arg(long)]
    pub json: bool,
    /// No progress bars.
    #[arg(long, short)]
    pub quiet: bool,
}

impl OutputArgs {
    /// Progress bars unless quiet or JSON.
    pub fn progress(&self) -> Progress {
        if self.quiet || self.json {
            Progress::hidden()
        } else {
            Progress::stderr()
        }
    }
}

/// Where new datasets go.
#[derive(Debug, Clone, Args)]
pub struct RootArgs {
    /// Datasets folder for the output id [default: $MINARI_DATASETS_PATH or ~/.minari/datasets].
    #[arg(long, value_name = "DIR")]
    pub root: Option<PathBuf>,
}
