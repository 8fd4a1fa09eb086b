//! `seabo annotate`: relabel rewards with SEABO (or OTR, PWIL, UDS, ORIL) into a new Minari dataset.

use anyhow::{bail, Context, Result};
use seabo_core::LabellerConfig;
use seabo_data::{AnnotateOptions, Format, LabellerSpec};

use crate::args::{env_spec_of, D4rlArgs, ExpertArgs, LabellingFlags, OutputArgs, RootArgs};

/// Arguments of `seabo annotate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset to relabel: a Minari id (under $MINARI_DATASETS_PATH), a dataset folder, or a D4RL .hdf5 file.
    pub dataset: String,
    /// The expert [default: the dataset environment's default expert dataset, see `seabo envs`].
    #[command(flatten)]
    pub expert: ExpertArgs,
    /// Id of the new dataset (e.g. mujoco/hopper/medium-seabo-v0).
    #[arg(long)]
    pub out: String,
    /// Storage format of the new dataset: hdf5, arrow or parquet [default: the source's].
    #[arg(long, value_parser = parse_format)]
    pub format: Option<Format>,
    /// Replace the output dataset if it exists.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub labelling: LabellingFlags,
    #[command(flatten)]
    pub d4rl: D4rlArgs,
    #[command(flatten)]
    pub root: RootArgs,
    #[command(flatten)]
    pub output: OutputArgs,
}

pub(crate) fn parse_format(s: &str) -> Result<Format, String> {
    s.parse().map_err(|e: seabo_data::DataError| e.to_string())
}

/// Runs `seabo annotate`.
pub fn run(a: &Args) -> Result<()> {
    let env = env_spec_of(&a.dataset, &a.d4rl).with_context(|| format!("cannot read {}", a.dataset))?;
    let Some(expert) = a.expert.or_env_default(env.as_ref()) else {
        bail!(
            "annotate needs --expert: an expert dataset id or path, or \"self\" for the dataset's own best \
             episode(s) ({} was not recorded in an environment with a default expert; see `seabo envs`)",
            a.dataset
        );
    };
    if a.expert.expert.is_none() && !(a.output.json || a.output.quiet) {
        let env = env.as_ref().expect("a default expert comes from an env spec");
        eprintln!(
            "expert: {} (the default of {}; pass --expert to choose another)",
            expert.expert.as_deref().unwrap_or(""),
            env.id
        );
    }
    let (labeller, key_leaves) = a.labelling.labelling(&env.as_ref().map(|e| e.seabo.clone()).unwrap_or_default())?;
    let opts = AnnotateOptions {
        dataset: a.dataset.clone(),
        expert: expert.spec()?.expect("or_env_default names an expert"),
        out_id: a.out.clone(),
        labeller,
        format: a.format,
        force: a.force,
        root: a.root.root.clone(),
        d4rl: a.d4rl.options(),
        key_leaves,
    };
    let report =
        seabo_data::annotate(&opts, &a.output.progress()).with_context(|| format!("cannot annotate {}", a.dataset))?;
    if a.output.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "wrote {} ({}, {} episodes, {} steps) to {}",
            report.out_id,
            report.format,
            report.episodes,
            report.steps,
            report.path.display()
        );
        println!(
            "expert: {} episode(s) {:?} of {} ({} transitions, returns {:?})",
            report.expert.episode_ids.len(),
            report.expert.episode_ids,
            report.expert.dataset_id,
            report.expert.transitions,
            report.expert.episode_returns.iter().map(|r| (r * 10.0).round() / 10.0).collect::<Vec<_>>()
        );
        match &report.labeller {
            LabellerSpec::Kernel(LabellerConfig::Seabo(c)) => println!(
                "config: mode {} k {} alpha {} beta {} metric {} divide_by_action_dim {} bias {}",
                c.mode, c.k, c.alpha, c.beta, c.metric, c.divide_by_action_dim, c.bias
            ),
            other => println!("labeller: {}", serde_json::to_string(other)?),
        }
        if report.expert_steps_added > 0 {
            println!("expert transitions added: {}", report.expert_steps_added);
        }
        if report.key_leaves.iter().any(|l| !l.is_empty()) {
            println!("key observation leaves: {}", report.key_leaves.join(", "));
        }
        println!(
            "reward per step: mean {:.4} std {:.4} min {:.4} max {:.4}; per episode: mean {:.2} min {:.2} max {:.2}",
            report.reward.mean,
            report.reward.std,
            report.reward.min,
            report.reward.max,
            report.episode_return.mean,
            report.episode_return.min,
            report.episode_return.max
        );
        println!("done in {:.2} s", report.seconds);
    }
    Ok(())
}
