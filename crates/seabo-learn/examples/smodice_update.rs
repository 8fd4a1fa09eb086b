//! Discriminator steps and one SMODICE update from a given state, batch and random draws, for
//! comparing them with a PyTorch transcription of its authors' (`tests/test_smodice_torch.py`,
//! `benchmarks/smodice_torch.py`).
//!
//! Reads one JSON object on stdin ([`update_json`]'s) whose `"config"` holds SMODICE table
//! fields; `"disc_steps"` (optional) a list of `{"expert_observations", "observations", "mix"}`,
//! discriminator steps run first, in order, from a fresh optimiser; `"batch"` (optional)
//! `{"observations", "actions", "next_observations", "not_done", "initial_observations"}` and
//! `"draws"` `{"noise"}`. Prints the update's statistics, each discriminator step's
//! (`"disc_stats"`) and every tensor after them.
//! `cargo run --release -p seabo-learn --example smodice_update < input.json`

#[path = "update_json/mod.rs"]
mod update_json;

use seabo_learn::algos::smodice::{Draws, SmodiceAgent, SmodiceConfig};
use seabo_learn::{Batch, Learner};
use serde_json::{json, Value};
use update_json::{count, floats, print_output, read_input, state};

fn main() {
    let input = read_input();
    let cfg: SmodiceConfig = serde_json::from_value(input["config"].clone()).expect("config: SMODICE table fields");
    let (o, a) = (count(&input, "obs_dim"), count(&input, "action_dim"));
    let mut agent = SmodiceAgent::new(cfg, o, a, 0).expect("a valid config");
    agent.import(&state(&input), count(&input, "step") as u64).expect("a state of the learner's shapes");
    let steps = input["disc_steps"].as_array().cloned().unwrap_or_default();
    let disc_stats: Vec<Value> = steps
        .iter()
        .map(|s| {
            let (e, x, m) = (floats(s, "expert_observations"), floats(s, "observations"), floats(s, "mix"));
            let stats = agent.disc_step_with(&e, &x, &m).expect("a discriminator step");
            Value::Object(stats.into_iter().map(|(k, v)| (k.to_string(), json!(v))).collect())
        })
        .collect();
    let stats = match input.get("batch") {
        Some(b) => {
            let observations = floats(b, "observations");
            let size = observations.len() / o;
            let batch = Batch {
                size,
                observations,
                actions: floats(b, "actions"),
                rewards: Vec::new(), // SMODICE's rewards are its discriminator's, set below
                next_observations: floats(b, "next_observations"),
                not_done: floats(b, "not_done"),
                initial_observations: floats(b, "initial_observations"),
                ..Batch::default()
            };
            let mut batch = batch;
            batch.rewards = agent.rewards(&batch.observations);
            let draws = Draws { noise: floats(&input["draws"], "noise") };
            agent.update_with(&batch, &draws).expect("an update")
        }
        None => Vec::new(),
    };
    print_output(stats, &agent, &[("disc_stats", json!(disc_stats))]);
}
