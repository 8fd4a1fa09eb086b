//! One CQL update from a given state, batch and random draws, for comparing the update with a
//! PyTorch transcription of CORL's (`tests/test_cql_torch.py`, `benchmarks/cql_torch.py`).
//!
//! Reads one JSON object on stdin: `{"config": {CQL table fields}, "obs_dim", "action_dim",
//! "step", "state": [{"name", "shape", "values"}, ...] (every tensor the learner exports),
//! "batch": {"observations", "actions", "rewards", "next_observations", "not_done"}, "draws":
//! {"pi", "next", "random", "current", "next_repeat"}}`; prints one line `{"stats": {...},
//! "state": [...]}`: the update's statistics and every tensor after it.
//! `cargo run --release -p seabo-learn --example cql_update < input.json`

use std::io::Read;

use seabo_learn::algos::cql::{CqlAgent, CqlConfig, Draws};
use seabo_learn::{Batch, Learner, NamedArray};
use serde_json::{json, Value};

fn floats(v: &Value, key: &str) -> Vec<f32> {
    let list = v[key].as_array().unwrap_or_else(|| panic!("`{key}` must be a list of numbers"));
    list.iter().map(|x| x.as_f64().unwrap_or_else(|| panic!("`{key}` holds a non-number")) as f32).collect()
}

fn count(v: &Value, key: &str) -> usize {
    v[key].as_u64().unwrap_or_else(|| panic!("`{key}` must be a count")) as usize
}

fn main() {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text).expect("reading stdin");
    let input: Value = serde_json::from_str(&text).expect("stdin is one JSON object");
    let cfg: CqlConfig = serde_json::from_value(input["config"].clone()).expect("config: CQL table fields");
    let (o, a) = (count(&input, "obs_dim"), count(&input, "action_dim"));
    let state: Vec<NamedArray> = input["state"]
        .as_array()
        .expect("`state` must be a list")
        .iter()
        .map(|t| NamedArray {
            name: t["name"].as_str().expect("a tensor's name").to_string(),
            shape: t["shape"]
                .as_array()
                .expect("a tensor's shape")
                .iter()
                .map(|d| d.as_u64().unwrap() as usize)
                .collect(),
            values: floats(t, "values"),
        })
        .collect();
    let b = &input["batch"];
    let rewards = floats(b, "rewards");
    let batch = Batch {
        size: rewards.len(),
        observations: floats(b, "observations"),
        actions: floats(b, "actions"),
        rewards,
        next_observations: floats(b, "next_observations"),
        not_done: floats(b, "not_done"),
        next_actions: Vec::new(),
    };
    let d = &input["draws"];
    let draws = Draws {
        pi: floats(d, "pi"),
        next: floats(d, "next"),
        random: floats(d, "random"),
        current: floats(d, "current"),
        next_repeat: floats(d, "next_repeat"),
    };
    let mut agent = CqlAgent::new(cfg, o, a, 0).expect("a valid config");
    agent.import(&state, count(&input, "step") as u64).expect("a state of the learner's shapes");
    let stats = agent.update_with(&batch, &draws).expect("an update");
    let stats: serde_json::Map<String, Value> = stats.into_iter().map(|(k, v)| (k.to_string(), json!(v))).collect();
    let state: Vec<Value> =
        agent.export().into_iter().map(|t| json!({"name": t.name, "shape": t.shape, "values": t.values})).collect();
    println!("{}", json!({"stats": stats, "state": state}));
}
