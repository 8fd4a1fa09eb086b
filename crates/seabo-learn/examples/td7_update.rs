//! One TD7 update from a given state, batch and smoothing noise, for comparing the update with
//! a PyTorch transcription of its authors' (`tests/test_td7_torch.py`,
//! `benchmarks/td7_torch.py`).
//!
//! Reads one JSON object on stdin ([`update_json`]'s) whose `"config"` holds TD7 table fields,
//! `"batch"` `{"observations", "actions", "rewards", "next_observations", "not_done"}` and
//! `"draws"` `{"noise"}` (the clipped smoothing noise, `B x A`); prints the update's
//! statistics, every tensor after it and the rows' new priorities.
//! `cargo run --release -p seabo-learn --example td7_update < input.json`

#[path = "update_json/mod.rs"]
mod update_json;

use seabo_learn::algos::td7::{Td7Agent, Td7Config};
use seabo_learn::{Batch, Learner};
use update_json::{count, floats, print_output, read_input, state};

fn main() {
    let input = read_input();
    let cfg: Td7Config = serde_json::from_value(input["config"].clone()).expect("config: TD7 table fields");
    let (o, a) = (count(&input, "obs_dim"), count(&input, "action_dim"));
    let state = state(&input);
    let b = &input["batch"];
    let observations = floats(b, "observations");
    let batch = Batch {
        size: observations.len() / o,
        observations,
        actions: floats(b, "actions"),
        rewards: floats(b, "rewards"),
        next_observations: floats(b, "next_observations"),
        not_done: floats(b, "not_done"),
        ..Batch::default()
    };
    let mut agent = Td7Agent::new(cfg, o, a, 0).expect("a valid config");
    agent.import(&state, count(&input, "step") as u64).expect("a state of the learner's shapes");
    let stats = agent.update_with(&batch, &floats(&input["draws"], "noise")).expect("an update");
    print_output(stats, &agent, &[]);
}
