//! `seabo info`: what a dataset holds; with `--expert`, how SEABO's rewards agree with its own.

use anyhow::{Context, Result};
use seabo_core::LabellerConfig;
use seabo_data::stats::{pearson, spearman, Stats};
use seabo_data::{LabelSource, LabellerSpec, PreparedLabelling};
use serde_json::{json, Value};

use crate::args::{env_spec_of, D4rlArgs, ExpertArgs, LabellingFlags, OutputArgs};

/// Arguments of `seabo info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A Minari id, a dataset folder, or a D4RL .hdf5 file.
    pub dataset: String,
    #[command(flatten)]
    pub expert: ExpertArgs,
    /// Draw SEABO return against true return per episode into this PNG (needs --expert).
    #[arg(long, value_name = "PNG")]
    pub plot: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub labelling: LabellingFlags,
    #[command(flatten)]
    pub d4rl: D4rlArgs,
    #[command(flatten)]
    pub output: OutputArgs,
}

fn stats_json(s: &Stats) -> Value {
    json!({"mean": s.mean, "std": s.std, "min": s.min, "max": s.max})
}

/// Runs `seabo info`.
pub fn run(a: &Args) -> Result<()> {
    let progress = a.output.progress();
    let d4rl = a.d4rl.options();
    let ds = seabo_data::load(&a.dataset, &d4rl, &progress).with_context(|| format!("cannot read {}", a.dataset))?;
    let env = env_spec_of(&a.dataset, &a.d4rl)?;
    let (labeller, key_leaves) = a.labelling.labelling(&env.map(|e| e.seabo).unwrap_or_default())?;
    let cols = key_leaves.resolve(&ds.observation_space)?;
    let returns: Vec<f64> = ds.episodes.iter().map(|e| e.ret()).collect();
    let mut out = dataset_json(&ds, &returns);
    out["key_observation_leaves"] = json!(cols.leaves);
    let spec = a.expert.spec()?;
    if a.plot.is_some() && spec.is_none() {
        anyhow::bail!("--plot needs --expert: it draws SEABO returns against the true returns");
    }
    if let Some(spec) = spec {
        let source = LabelSource::Loaded(&ds);
        let prepared = PreparedLabelling::prepare(source, &spec, &labeller, &key_leaves, &d4rl, &progress)?;
        let rewards = prepared.label_all(&ds.episodes, &progress)?;
        let labelled: Vec<f64> = rewards.iter().map(|r| r.iter().sum()).collect();
        let agreement = agreement_json(&ds, &prepared, &labeller, &rewards, &returns, &labelled);
        if let Some(png) = &a.plot {
            let rho = num(&agreement, "spearman_per_episode");
            crate::plot::returns_scatter(png, &ds.id, &returns, &labelled, rho)?;
            out["plot"] = json!(png);
        }
        out["seabo_rewards"] = agreement;
    }
    if a.output.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        print_dataset(&ds, &out, &cols.leaves);
        print_agreement(&out);
    }
    Ok(())
}

/// What the dataset holds: its spaces, episodes, lengths, returns (`returns`, one per episode)
/// and provenance.
fn dataset_json(ds: &seabo_data::Dataset, returns: &[f64]) -> Value {
    let lengths: Vec<f64> = ds.episodes.iter().map(|e| e.steps() as f64).collect();
    let terminated = ds.episodes.iter().filter(|e| e.terminations.last().copied().unwrap_or(false)).count();
    let truncated = ds.episodes.iter().filter(|e| e.truncations.last().copied().unwrap_or(false)).count();
    let best = returns.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i);
    let env_id = seabo_data::env_id_of(&ds.metadata);
    // the dataset's own reference returns, else the reference table of its env's spec
    let reference = env_id
        .as_deref()
        .and_then(|e| seabo_learn::run::dataset_reference(ds, e))
        .map(|r| json!({"min": r.min, "max": r.max, "source": r.source}));
    json!({
        "dataset_id": ds.id,
        "format": ds.metadata.get("data_format"),
        "env_id": env_id,
        "episodes": ds.episodes.len(),
        "steps": ds.total_steps(),
        "observation_space": ds.observation_space.structure(),
        "action_space": {"shape": ds.action_space.shape, "dtype": ds.action_space.dtype.name()},
        "episode_length": stats_json(&Stats::of(&lengths)),
        "episode_return": stats_json(&Stats::of(returns)),
        "best_episode": best,
        "episodes_terminated": terminated,
        "episodes_truncated": truncated,
        "ref_min_score": ds.metadata.get("ref_min_score"),
        "ref_max_score": ds.metadata.get("ref_max_score"),
        "score_reference": reference,
        "seabo": ds.metadata.get("seabo"),
        "has_eval_env_spec": ds.eval_env_spec().is_some(),
    })
}

/// How the labeller's `rewards` (one list per episode, summing to `labelled`) agree with the
/// dataset's own (episode `returns`).
fn agreement_json(
    ds: &seabo_data::Dataset,
    prepared: &PreparedLabelling,
    labeller: &LabellerSpec,
    rewards: &[Vec<f64>],
    returns: &[f64],
    labelled: &[f64],
) -> Value {
    let flat: Vec<f64> = rewards.iter().flatten().copied().collect();
    let true_flat: Vec<f64> = ds.episodes.iter().flat_map(|e| e.rewards.iter().copied()).collect();
    json!({
        "expert": prepared.expert(),
        "labeller": labeller.name(),
        "config": match labeller { LabellerSpec::Kernel(LabellerConfig::Seabo(c)) => json!(c), other => json!(other) },
        "reward": stats_json(&Stats::of(&flat)),
        "episode_return": stats_json(&Stats::of(labelled)),
        "pearson_per_step": pearson(&flat, &true_flat),
        "spearman_per_episode": spearman(labelled, returns),
    })
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or(f64::NAN)
}

/// The human summary of [`dataset_json`]'s `out`; `key_leaves` are the observation leaves in the key.
fn print_dataset(ds: &seabo_data::Dataset, out: &Value, key_leaves: &[String]) {
    let f = num;
    println!("dataset   {}  ({})", ds.id, out["format"].as_str().unwrap_or("?"));
    if let Some(e) = out["env_id"].as_str() {
        let eval = if ds.eval_env_spec().is_some() { "  (and an eval_env_spec)" } else { "" };
        println!("env       {e}{eval}");
    }
    println!(
        "episodes  {}  (terminated {}, truncated {})",
        ds.episodes.len(),
        out["episodes_terminated"],
        out["episodes_truncated"]
    );
    println!("steps     {}", ds.total_steps());
    if ds.observation_space.is_box() {
        println!("obs       {}", ds.observation_space.describe());
    } else {
        // the structure, then where each leaf sits in the flattened vector (gymnasium.spaces.flatten order)
        println!("obs       {}  (flattened: {} values)", ds.observation_space.describe(), ds.obs_dim());
        for l in ds.observation_space.leaves() {
            let in_key = if key_leaves.contains(&l.name()) { "in the SEABO key" } else { "not in the key" };
            println!(
                "  {:<24} Box{:?} {}  columns {}..{}  {in_key}",
                l.name(),
                l.shape,
                l.dtype.name(),
                l.offset,
                l.offset + l.dim
            );
        }
    }
    println!("actions   Box{:?} {}", ds.action_space.shape, ds.action_space.dtype.name());
    let l = &out["episode_length"];
    println!("length    mean {:.1}  min {:.0}  max {:.0}", f(l, "mean"), f(l, "min"), f(l, "max"));
    let r = &out["episode_return"];
    let best = out["best_episode"].as_u64().map_or("-".into(), |b| b.to_string());
    println!(
        "return    mean {:.2}  std {:.2}  min {:.2}  max {:.2}  (best episode {best})",
        f(r, "mean"),
        f(r, "std"),
        f(r, "min"),
        f(r, "max"),
    );
    let reference = &out["score_reference"];
    if let (Some(lo), Some(hi)) = (reference["min"].as_f64(), reference["max"].as_f64()) {
        let score = seabo_learn::dataset::normalized_score(f(r, "mean"), lo, hi);
        let score = score.map_or("-".into(), |s| format!("{s:.1}"));
        let source = reference["source"].as_str().unwrap_or("?");
        println!("ref score min {lo:.2}  max {hi:.2}  ({source}; normalized mean return {score})");
    } else {
        println!("ref score none: neither the dataset nor seabo's reference table has its env's (scores stay raw)");
    }
    let p = &out["seabo"]; // a Value: a key another writer left out prints as null
    if p.is_object() {
        println!(
            "seabo     relabelled from {} (expert {} episodes {})",
            p["source_dataset_id"], p["expert_dataset_id"], p["expert_episode_ids"]
        );
    }
}

/// The human summary of [`agreement_json`], if `out` holds one.
fn print_agreement(out: &Value) {
    let f = num;
    let Some(s) = out.get("seabo_rewards") else { return };
    let e = &s["expert"];
    println!("SEABO     expert {} episodes {} ({} transitions)", e["dataset_id"], e["episode_ids"], e["transitions"]);
    let rr = &s["reward"];
    println!(
        "  reward  mean {:.4}  std {:.4}  min {:.4}  max {:.4}",
        f(rr, "mean"),
        f(rr, "std"),
        f(rr, "min"),
        f(rr, "max")
    );
    let er = &s["episode_return"];
    println!("  return  mean {:.2}  min {:.2}  max {:.2}", f(er, "mean"), f(er, "min"), f(er, "max"));
    println!(
        "  agreement with the true rewards: Pearson per step {:.3}, Spearman per episode {:.3}",
        f(s, "pearson_per_step"),
        f(s, "spearman_per_episode")
    );
    if let Some(p) = out["plot"].as_str() {
        println!("plot      {p}");
    }
}
