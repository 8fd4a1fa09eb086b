//! One DemoDICE update from a given state, batch and random draws, for comparing the update
//! with a PyTorch transcription of its authors' (`tests/test_demodice_torch.py`,
//! `benchmarks/demodice_torch.py`).
//!
//! Reads one JSON object on stdin ([`update_json`]'s) whose `"config"` holds DemoDICE table
//! fields, `"batch"` `{"observations", "actions", "next_observations", "expert_observations",
//! "expert_actions", "expert_next_observations", "initial_observations"}` and `"draws"`
//! `{"mix", "shuffle", "nu_mix"}`; prints the update's statistics and every tensor after it.
//! `cargo run --release -p seabo-learn --example demodice_update < input.json`

#[path = "update_json/mod.rs"]
mod update_json;

use seabo_learn::algos::demodice::{DemodiceAgent, DemodiceConfig, Draws};
use seabo_learn::{Batch, Learner};
use update_json::{count, floats, print_output, read_input, state};

fn main() {
    let input = read_input();
    let cfg: DemodiceConfig = serde_json::from_value(input["config"].clone()).expect("config: DemoDICE table fields");
    let (o, a) = (count(&input, "obs_dim"), count(&input, "action_dim"));
    let state = state(&input);
    let b = &input["batch"];
    let observations = floats(b, "observations");
    let size = observations.len() / o;
    let batch = Batch {
        size,
        observations,
        actions: floats(b, "actions"),
        // DemoDICE reads neither
        rewards: vec![0.0; size],
        not_done: vec![1.0; size],
        next_observations: floats(b, "next_observations"),
        expert_observations: floats(b, "expert_observations"),
        expert_actions: floats(b, "expert_actions"),
        expert_next_observations: floats(b, "expert_next_observations"),
        initial_observations: floats(b, "initial_observations"),
        ..Batch::default()
    };
    let d = &input["draws"];
    let shuffle = d["shuffle"].as_array().expect("`shuffle` must be a list of row indices");
    let draws = Draws {
        mix: floats(d, "mix"),
        shuffle: shuffle.iter().map(|i| i.as_u64().expect("`shuffle` holds row indices") as usize).collect(),
        nu_mix: floats(d, "nu_mix"),
    };
    let mut agent = DemodiceAgent::new(cfg, o, a, 0).expect("a valid config");
    agent.import(&state, count(&input, "step") as u64).expect("a state of the learner's shapes");
    let stats = agent.update_with(&batch, &draws).expect("an update");
    print_output(stats, &agent, &[]);
}
