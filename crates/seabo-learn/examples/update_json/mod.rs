//! The JSON of the one-update examples (`cql_update`, `demodice_update`, `smodice_update`, `td7_update`): one object on stdin
//! with `"config"`, `"obs_dim"`, `"action_dim"`, `"step"`, `"state"` (every tensor the learner
//! exports, `[{"name", "shape", "values"}, ...]`), `"batch"` and `"draws"`; one line on stdout,
//! `{"stats": {...}, "state": [...]}`.

use std::io::Read;

use seabo_learn::{Learner, NamedArray, Stats};
use serde_json::{json, Value};

/// The input document.
pub fn read_input() -> Value {
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text).expect("reading stdin");
    serde_json::from_str(&text).expect("stdin is one JSON object")
}

/// The list of numbers `v[key]`, as `f32`.
pub fn floats(v: &Value, key: &str) -> Vec<f32> {
    let list = v[key].as_array().unwrap_or_else(|| panic!("`{key}` must be a list of numbers"));
    list.iter().map(|x| x.as_f64().unwrap_or_else(|| panic!("`{key}` holds a non-number")) as f32).collect()
}

/// The count `v[key]`.
pub fn count(v: &Value, key: &str) -> usize {
    v[key].as_u64().unwrap_or_else(|| panic!("`{key}` must be a count")) as usize
}

/// The input's `"state"` tensors.
pub fn state(input: &Value) -> Vec<NamedArray> {
    input["state"]
        .as_array()
        .expect("`state` must be a list")
        .iter()
        .map(|t| NamedArray {
            name: t["name"].as_str().expect("a tensor's name").to_string(),
            shape: t["shape"]
                .as_array()
                .expect("a tensor's shape")
                .iter()
                .map(|d| d.as_u64().expect("a dimension") as usize)
                .collect(),
            values: floats(t, "values"),
        })
        .collect()
}

/// Prints the update's statistics, the learner's every tensor after it, for a learner that
/// samples by priority the batch rows' new priorities (`"priorities"`), and `extra` fields.
pub fn print_output(stats: Stats, learner: &dyn Learner, extra: &[(&str, Value)]) {
    let stats: serde_json::Map<String, Value> = stats.into_iter().map(|(k, v)| (k.to_string(), json!(v))).collect();
    let state: Vec<Value> =
        learner.export().into_iter().map(|t| json!({"name": t.name, "shape": t.shape, "values": t.values})).collect();
    let mut out = json!({"stats": stats, "state": state});
    if let Some(p) = learner.priorities() {
        out["priorities"] = json!(p);
    }
    for (k, v) in extra {
        out[*k] = v.clone();
    }
    println!("{out}");
}
