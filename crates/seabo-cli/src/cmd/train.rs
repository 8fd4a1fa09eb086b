//! `seabo train` and `seabo eval`: IQL on a Minari/D4RL dataset with dataset or SEABO
//! rewards, evaluated in Gymnasium (seabo-iql).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use seabo_iql::gym::{init_embedded_python, plot_learning_curve, GymEvaluator};
use seabo_iql::{ActorKind, Backend, OfflineDataset, RewardScaling, RewardSource, TrainConfig, TrainOptions};
use serde::{Deserialize, Serialize};

use crate::args::{env_id_of, env_spec_of, D4rlArgs, ExpertArgs, OutputArgs, RewardArgs};

/// Arguments of `seabo train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// The dataset: a Minari id (under $MINARI_DATASETS_PATH), a dataset folder, or a D4RL .hdf5 file. Not needed with --resume.
    #[arg(required_unless_present = "resume")]
    pub dataset: Option<String>,
    /// Train on SEABO rewards against this expert (id, path, or "self"); without it, on the dataset's rewards.
    #[command(flatten)]
    pub expert: ExpertArgs,
    #[command(flatten)]
    pub reward: RewardArgs,
    /// Run directory (metrics.jsonl, config.toml, checkpoint.iql, learning_curve.png).
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the killed or stopped run in this directory (its stored config and data are reused).
    #[arg(long, value_name = "RUN_DIR")]
    pub resume: Option<PathBuf>,
    /// TOML file with any TrainConfig fields (flags below override it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Gradient steps [default: 1000000].
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Evaluate every N steps (0: only at the end) [default: 5000].
    #[arg(long)]
    pub eval_every: Option<u64>,
    /// Episodes per evaluation [default: 10].
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Checkpoint every N steps (0: only at the end) [default: 50000].
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Average and log training losses every N steps [default: 1000].
    #[arg(long)]
    pub log_every: Option<u64>,
    /// Minibatch size [default: 256].
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Width of the two hidden layers of every network [default: 256].
    #[arg(long)]
    pub hidden_size: Option<usize>,
    /// Expectile of the value regression [default: 0.7].
    #[arg(long)]
    pub expectile: Option<f64>,
    /// AWR inverse temperature [default: 3.0]; 0 gives behaviour cloning.
    #[arg(long)]
    pub temperature: Option<f64>,
    /// Discount [default: 0.99].
    #[arg(long)]
    pub discount: Option<f64>,
    /// Learning rate of all three Adam optimisers [default: 3e-4].
    #[arg(long)]
    pub lr: Option<f64>,
    /// Actor: deterministic or gaussian [default: deterministic].
    #[arg(long, value_parser = parse_actor)]
    pub actor: Option<ActorKind>,
    /// Gradient implementation: fused (hand-written gradients on gemm, parallel over the
    /// networks; the fastest on CPU), burn (burn's autodiff on its flex CPU backend, the
    /// reference), wgpu or cuda (burn's autodiff on a GPU; builds with the cargo feature of
    /// that name) [default: fused]. Same math; results differ by float rounding.
    #[arg(long)]
    pub iql_backend: Option<Backend>,
    /// Normalise observations with the dataset's mean and std.
    #[arg(long)]
    pub normalize_states: bool,
    /// Reward scaling of the chosen rewards: none or locomotion [default: locomotion for dataset rewards, none for SEABO].
    #[arg(long, value_parser = parse_scaling)]
    pub reward_scaling: Option<RewardScaling>,
    /// Do not evaluate in Gymnasium (no Python needed).
    #[arg(long)]
    pub no_eval: bool,
    /// Evaluation episodes run in lockstep as one policy batch [default: all of them].
    #[arg(long)]
    pub lockstep: Option<usize>,
    /// Virtual environment whose packages (gymnasium, mujoco) the embedded Python uses [default: $VIRTUAL_ENV].
    #[arg(long, value_name = "VENV")]
    pub python: Option<PathBuf>,
    #[command(flatten)]
    pub d4rl: D4rlArgs,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// Arguments of `seabo eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// A run directory made by `seabo train`.
    pub run_dir: PathBuf,
    /// Episodes [default: 10].
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Seed of the first episode (episode i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Episodes run in lockstep [default: all].
    #[arg(long)]
    pub lockstep: Option<usize>,
    /// Gymnasium id to evaluate in [default: the run's dataset env].
    #[arg(long)]
    pub env_id: Option<String>,
    /// Virtual environment for the embedded Python [default: $VIRTUAL_ENV].
    #[arg(long, value_name = "VENV")]
    pub python: Option<PathBuf>,
    #[command(flatten)]
    pub output: OutputArgs,
}

fn parse_actor(s: &str) -> Result<ActorKind, String> {
    match s {
        "deterministic" => Ok(ActorKind::Deterministic),
        "gaussian" => Ok(ActorKind::Gaussian),
        o => Err(format!("{o:?}: expected deterministic or gaussian")),
    }
}
fn parse_scaling(s: &str) -> Result<RewardScaling, String> {
    match s {
        "none" => Ok(RewardScaling::None),
        "locomotion" => Ok(RewardScaling::Locomotion),
        o => Err(format!("{o:?}: expected none or locomotion")),
    }
}

/// What `seabo train` needs to rebuild its data on `--resume`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Invocation {
    dataset: String,
    expert: Option<String>,
    expert_episodes: Option<usize>,
    expert_ids: Option<Vec<usize>>,
    seabo: seabo_core::SeaboConfig,
    env_id: Option<String>,
    max_episode_steps: Option<usize>,
    no_eval: bool,
    lockstep: Option<usize>,
}

const INVOCATION_FILE: &str = "invocation.json";

/// Converts a seabo-data dataset to the trainer's flat transitions.
pub fn to_offline(ds: &seabo_data::Dataset, env_override: Option<&str>) -> Result<OfflineDataset> {
    let (observations, actions, next_observations) = ds.all_transitions();
    let mut rewards = Vec::new();
    let mut terminations = Vec::new();
    let mut truncations = Vec::new();
    for e in &ds.episodes {
        rewards.extend_from_slice(&e.rewards);
        terminations.extend_from_slice(&e.terminations);
        let mut t = e.truncations.clone();
        // An episode cut without either flag (e.g. the end of a file) still ends here.
        if let (Some(last), Some(&term)) = (t.last_mut(), e.terminations.last()) {
            *last = *last || !term;
        }
        truncations.extend(t);
    }
    let env_id = match env_override {
        Some(e) => e.to_string(),
        None => env_id_of(&ds.metadata).unwrap_or_default(),
    };
    let num = |k: &str| ds.metadata.get(k).and_then(|v| v.as_f64());
    Ok(OfflineDataset {
        env_id,
        obs_dim: ds.obs_dim(),
        action_dim: ds.action_dim(),
        observations,
        actions,
        rewards,
        next_observations,
        terminations,
        truncations,
        ref_min_score: num("ref_min_score"),
        ref_max_score: num("ref_max_score"),
    })
}

fn should_stop() -> bool {
    seabo_data::atomic::check_cancel().is_err()
}

fn load_data(inv: &Invocation, out: &OutputArgs) -> Result<(OfflineDataset, RewardSource)> {
    let d4rl = D4rlArgs { env_id: inv.env_id.clone(), max_episode_steps: inv.max_episode_steps };
    let progress = out.progress();
    let ds = seabo_data::load(&inv.dataset, &d4rl.options(), &progress)
        .with_context(|| format!("cannot load {}", inv.dataset))?;
    let data = to_offline(&ds, inv.env_id.as_deref())?;
    let ea = ExpertArgs {
        expert: inv.expert.clone(),
        expert_episodes: inv.expert_episodes,
        expert_ids: inv.expert_ids.clone(),
    };
    let source = match ea.spec()? {
        None => RewardSource::Dataset,
        Some(spec) => {
            let (other, info) = seabo_data::annotate::choose_expert(&ds, &spec, &d4rl.options(), &progress)
                .context("cannot choose the expert")?;
            let eds = other.as_ref().unwrap_or(&ds);
            // Same width checks and messages as `seabo annotate`.
            seabo_data::annotate::build_index(&ds, eds, &info, &inv.seabo).context("cannot build the SEABO index")?;
            let (s, a, s2) = eds.transitions(&info.episode_ids);
            let n = s.len() / eds.obs_dim().max(1);
            let expert = OfflineDataset {
                env_id: data.env_id.clone(),
                obs_dim: eds.obs_dim(),
                action_dim: eds.action_dim(),
                observations: s,
                actions: a,
                rewards: vec![0.0; n],
                next_observations: s2,
                terminations: vec![false; n],
                truncations: vec![false; n],
                ref_min_score: None,
                ref_max_score: None,
            };
            if !out.json && !out.quiet {
                eprintln!(
                    "SEABO expert: episode(s) {:?} of {} ({} transitions)",
                    info.episode_ids, info.dataset_id, info.transitions
                );
            }
            RewardSource::Seabo { expert, config: inv.seabo.clone() }
        }
    };
    Ok((data, source))
}

fn evaluator(env_id: &str, obs: usize, act: usize, lockstep: usize, python: Option<&Path>) -> Result<GymEvaluator> {
    if env_id.is_empty() {
        bail!("the dataset names no environment (no env_spec in its metadata): pass --env-id, or --no-eval");
    }
    init_embedded_python(python)?;
    Ok(GymEvaluator::new(env_id, obs, act, lockstep)?)
}

/// What a `seabo train` call did (its `--json` output, and what `seabo.train` returns).
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Gradient steps taken in total.
    pub steps: u64,
    /// Steps per second in this call.
    pub steps_per_second: f64,
    /// The last evaluation, if any.
    pub last_eval: Option<seabo_iql::EvalRecord>,
    /// The learning-curve PNG, when the run was evaluated.
    pub learning_curve: Option<PathBuf>,
}

/// Trains (or resumes) a run as `seabo train` does, with progress bars unless quiet/JSON.
pub fn train(a: &TrainArgs) -> Result<TrainReport> {
    let (run_dir, inv, cfg, resume) = match &a.resume {
        Some(dir) => {
            let p = dir.join(INVOCATION_FILE);
            let text = std::fs::read_to_string(&p).with_context(|| format!("cannot resume {}: no {}", dir.display(), p.display()))?;
            let inv: Invocation = serde_json::from_str(&text).with_context(|| format!("bad {}", p.display()))?;
            (dir.clone(), inv, TrainConfig::default(), true)
        }
        None => {
            let mut cfg = match &a.config {
                Some(p) => TrainConfig::from_toml_file(p)?,
                None => TrainConfig::default(),
            };
            if let Some(v) = a.steps { cfg.steps = v }
            if let Some(v) = a.seed { cfg.seed = v }
            if let Some(v) = a.eval_every { cfg.eval_every = v }
            if let Some(v) = a.eval_episodes { cfg.eval_episodes = v }
            if let Some(v) = a.checkpoint_every { cfg.checkpoint_every = v }
            if let Some(v) = a.log_every { cfg.log_every = v }
            if let Some(v) = a.batch_size { cfg.iql.batch_size = v }
            if let Some(v) = a.hidden_size { cfg.iql.hidden_size = v }
            if let Some(v) = a.expectile { cfg.iql.expectile = v }
            if let Some(v) = a.temperature { cfg.iql.temperature = v }
            if let Some(v) = a.discount { cfg.iql.discount = v }
            if let Some(v) = a.lr {
                cfg.iql.actor_lr = v;
                cfg.iql.critic_lr = v;
                cfg.iql.value_lr = v;
            }
            if let Some(v) = a.actor { cfg.iql.actor = v }
            if let Some(v) = a.iql_backend { cfg.iql.backend = v }
            if a.normalize_states { cfg.normalize_states = true }
            if let Some(s) = a.reward_scaling {
                if a.expert.expert.is_some() { cfg.reward.seabo_scaling = s } else { cfg.reward.dataset_scaling = s }
            }
            cfg.validate()?;
            let inv = Invocation {
                dataset: a.dataset.clone().expect("clap requires it"),
                expert: a.expert.expert.clone(),
                expert_episodes: a.expert.expert_episodes,
                expert_ids: a.expert.expert_ids.clone(),
                seabo: {
                    let env = env_spec_of(a.dataset.as_deref().expect("clap requires it"), &a.d4rl)?;
                    a.reward.config(&env.map(|e| e.seabo).unwrap_or_default())
                },
                env_id: a.d4rl.env_id.clone(),
                max_episode_steps: a.d4rl.max_episode_steps,
                no_eval: a.no_eval,
                lockstep: a.lockstep,
            };
            (a.out.clone().expect("clap requires it"), inv, cfg, false)
        }
    };
    let (data, source) = load_data(&inv, &a.output)?;
    let mut ev = if inv.no_eval || a.no_eval {
        None
    } else {
        let lockstep = inv.lockstep.unwrap_or(cfg.eval_episodes.max(1));
        Some(evaluator(&data.env_id, data.obs_dim, data.action_dim, lockstep, a.python.as_deref())?)
    };
    if !resume {
        std::fs::create_dir_all(&run_dir).with_context(|| format!("cannot create {}", run_dir.display()))?;
        if run_dir.join(seabo_iql::train::CHECKPOINT_FILE).exists() {
            bail!("{} already holds a run; continue it with --resume {0} or choose another --out", run_dir.display());
        }
        std::fs::write(run_dir.join(INVOCATION_FILE), serde_json::to_string_pretty(&inv)?)?;
    }
    let opts = TrainOptions {
        resume,
        progress: !(a.output.quiet || a.output.json),
        stop_after: None,
        should_stop: Some(should_stop),
    };
    let summary = seabo_iql::train(
        &data,
        &source,
        cfg,
        &run_dir,
        ev.as_mut().map(|e| e as &mut dyn seabo_iql::Evaluator),
        &opts,
    );
    let summary = match summary {
        Err(seabo_iql::IqlError::Interrupted { step }) => {
            return Err(seabo_data::DataError::Interrupted).with_context(|| {
                format!("training stopped at step {step}; continue with: seabo train --resume {}", run_dir.display())
            })
        }
        other => other?,
    };
    let learning_curve = if ev.is_some() {
        plot_learning_curve(&run_dir, &format!("IQL on {}", inv.dataset)).unwrap_or_else(|e| {
            eprintln!("warning: no learning curve: {e}");
            None
        })
    } else {
        None
    };
    Ok(TrainReport {
        run_dir,
        steps: summary.steps,
        steps_per_second: summary.steps_per_second,
        last_eval: summary.last_eval,
        learning_curve,
    })
}

/// Runs `seabo train` and prints its summary.
pub fn run_train(a: &TrainArgs) -> Result<()> {
    let r = train(a)?;
    if a.output.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!("trained {} steps ({:.0} steps/s) into {}", r.steps, r.steps_per_second, r.run_dir.display());
    if let Some(e) = &r.last_eval {
        match e.normalized_mean {
            Some(n) => println!(
                "evaluation at step {}: normalized score {n:.1} ± {:.1} (return {:.1} ± {:.1}, {} episodes)",
                e.step, e.normalized_std.unwrap_or(0.0), e.return_mean, e.return_std, e.episodes
            ),
            None => println!("evaluation at step {}: return {:.1} ± {:.1} ({} episodes)", e.step, e.return_mean, e.return_std, e.episodes),
        }
    }
    if let Some(p) = r.learning_curve {
        println!("learning curve: {}", p.display());
    }
    Ok(())
}

/// Runs `seabo eval`.
pub fn run_eval(a: &EvalArgs) -> Result<()> {
    let ckpt = a.run_dir.join(seabo_iql::train::CHECKPOINT_FILE);
    let c = seabo_iql::checkpoint::load(&ckpt)?;
    let env_id = a.env_id.clone().unwrap_or_else(|| c.header.env_id.clone());
    let mut ev = evaluator(
        &env_id,
        c.header.obs_dim,
        c.header.action_dim,
        a.lockstep.unwrap_or(a.episodes.max(1)),
        a.python.as_deref(),
    )?;
    let agent = c.agent()?;
    let rec = seabo_iql::train::evaluate_agent(
        &agent,
        &mut ev,
        a.episodes,
        a.seed,
        (c.header.ref_min_score, c.header.ref_max_score),
    )?;
    if a.output.json {
        println!("{}", serde_json::to_string(&rec)?);
    } else {
        match rec.normalized_mean {
            Some(n) => println!(
                "{} after {} steps on {env_id}: normalized score {n:.1} ± {:.1} (return {:.1} ± {:.1}, {} episodes)",
                a.run_dir.display(), rec.step, rec.normalized_std.unwrap_or(0.0), rec.return_mean, rec.return_std, rec.episodes
            ),
            None => println!(
                "{} after {} steps on {env_id}: return {:.1} ± {:.1} ({} episodes)",
                a.run_dir.display(), rec.step, rec.return_mean, rec.return_std, rec.episodes
            ),
        }
    }
    Ok(())
}
