//! One CQL update from a given state, batch and random draws, for comparing the update with a
//! PyTorch transcription of CORL's (`tests/test_cql_torch.py`, `benchmarks/cql_torch.py`).
//!
//! Reads one JSON object on stdin: `{"config": {CQL table fields}, "obs_dim", "action_dim",
//! "step", "state": [{"name", "shape", "values"}, ...] (every tensor the learner exports),
//! "batch": {"observations", "actions", "rewards", "next_observations", "not_done"}, "draws":
//! {"pi", "next", "random", "current", "next_repeat"}}`; prints one line `{"stats": {...},
//! "state": [...]}`: the update's statistics and every tensor after it.
//! `cargo run --release -p seabo-learn --example cql_update < input.json`

#[path = "update_json/mod.rs"]
mod update_json;

use seabo_learn::algos::cql::{CqlAgent, CqlConfig, Draws};
use seabo_learn::{Batch, Learner};
use update_json::{count, floats, print_output, read_input, state};

fn main() {
    let input = read_input();
    let cfg: CqlConfig = serde_json::from_value(input["config"].clone()).expect("config: CQL table fields");
    let (o, a) = (count(&input, "obs_dim"), count(&input, "action_dim"));
    let state = state(&input);
    let b = &input["batch"];
    let rewards = floats(b, "rewards");
    let batch = Batch {
        size: rewards.len(),
        observations: floats(b, "observations"),
        actions: floats(b, "actions"),
        rewards,
        next_observations: floats(b, "next_observations"),
        not_done: floats(b, "not_done"),
        ..Batch::default()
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
    print_output(stats, &agent, &[]);
}
