//! Decision Transformer updates from a given state, batches and dropout keep-masks, and its
//! action on a history, for comparing them with a PyTorch transcription of its authors'
//! (`tests/test_dt_torch.py`, `benchmarks/dt_torch.py`).
//!
//! Reads one JSON object on stdin ([`update_json`]'s) whose `"config"` holds `dt` table
//! fields; `"updates"` a list of `{"batch", "draws"}` run in order: `"batch"` a `get_batch`
//! batch (`"states"` [B, K, S] normalised, `"actions"`, `"returns_to_go"` [B, K] already over
//! `scale`, `"timesteps"`, `"mask"`), `"draws"` the keep-masks by site (`"embd"`,
//! `"blocks.i.attn"`, ...; none for a rate of 0). Prints the last update's statistics, every
//! update's (`"all_stats"`) and every tensor after them (`condition` included).
//! `cargo run --release -p seabo-learn --example dt_update < input.json`

#[path = "update_json/mod.rs"]
mod update_json;

use seabo_learn::algos::dt::{DtAgent, DtConfig, Masks};
use seabo_learn::{Batch, Learner, NamedArray, ObsNorm, PolicyInput};
use serde_json::{json, Value};
use update_json::{count, floats, print_output, read_input, state};

fn main() {
    let input = read_input();
    let cfg: DtConfig = serde_json::from_value(input["config"].clone()).expect("config: dt table fields");
    let (o, a) = (count(&input, "obs_dim"), count(&input, "action_dim"));
    let (k, scale, layers) = (cfg.context_len, cfg.scale, cfg.n_layer);
    let mut agent = DtAgent::new(cfg, o, a, 0).expect("a valid config");
    let mut arrays = state(&input);
    if !arrays.iter().any(|t| t.name == "condition") {
        arrays.push(NamedArray { name: "condition".into(), shape: vec![2], values: vec![0.0, 1.0] });
    }
    agent.import(&arrays, count(&input, "step") as u64).expect("a state of the learner's shapes");
    let updates = input["updates"].as_array().cloned().unwrap_or_default();
    let mut all = Vec::new();
    let mut stats = Vec::new();
    for u in &updates {
        let b = &u["batch"];
        let mask = floats(b, "mask");
        let batch = Batch {
            size: mask.len() / k,
            window: k,
            observations: floats(b, "states"),
            actions: floats(b, "actions"),
            returns_to_go: floats(b, "returns_to_go").iter().map(|&r| (f64::from(r) * scale) as f32).collect(),
            timesteps: floats(b, "timesteps").iter().map(|&t| t as u32).collect(),
            mask,
            ..Batch::default()
        };
        let d = &u["draws"];
        let site = |name: &str| if d.get(name).is_some() { floats(d, name) } else { Vec::new() };
        let per_layer = |kind: &str| -> Vec<Vec<f32>> {
            let v: Vec<Vec<f32>> = (0..layers).map(|i| site(&format!("blocks.{i}.{kind}"))).collect();
            if v.iter().all(Vec::is_empty) {
                Vec::new()
            } else {
                v
            }
        };
        let masks = Masks {
            embd: site("embd"),
            attn: per_layer("attn"),
            attn_resid: per_layer("attn_resid"),
            mlp_resid: per_layer("mlp_resid"),
        };
        stats = agent.update_with(&batch, Some(&masks)).expect("an update");
        all.push(Value::Object(stats.iter().map(|(k, v)| (k.to_string(), json!(v))).collect()));
    }
    let mut actions = Vec::new();
    if let Some(ep) = input.get("episode") {
        let (mean, std) = (floats(ep, "obs_mean"), floats(ep, "obs_std"));
        let f64s = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<_>>();
        let norm = ObsNorm::new(f64s(mean), f64s(std), o).expect("obs_mean and obs_std of the observations' width");
        agent.set_obs_norm(norm);
        let obs = f64s(floats(ep, "observations"));
        let rewards = f64s(floats(ep, "rewards"));
        let mut policy = agent.episode_policy().expect("an episode policy");
        for (t, row) in obs.chunks(o).enumerate() {
            let r = if t == 0 { 0.0 } else { rewards[t - 1] };
            let input = PolicyInput { observations: row, episodes: &[7], rewards: &[r] };
            actions.push(policy.act(&input).expect("an action"));
        }
    }
    print_output(stats, &agent, &[("all_stats", json!(all)), ("actions", json!(actions))]);
}
