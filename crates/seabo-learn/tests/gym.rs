//! Evaluation in real Gymnasium environments through an embedded interpreter
//! (`cargo test -p seabo-learn --features python`, with `VIRTUAL_ENV` pointing at a venv
//! holding gymnasium[mujoco]).
#![cfg(feature = "python")]

use seabo_learn::gym::{init_embedded_python, GymEvaluator};
use seabo_learn::run::EnvRecipe;
use seabo_learn::{Evaluator, IqlAgent, IqlConfig, LearnError, PolicyInput};

fn id(s: &str) -> EnvRecipe {
    EnvRecipe::Id(s.to_string())
}

fn setup() {
    init_embedded_python(None).expect("gymnasium importable (set VIRTUAL_ENV)");
}

#[test]
fn hopper_episodes_run_in_lockstep_and_are_seeded() {
    setup();
    let agent = IqlAgent::new(IqlConfig { hidden_size: 16, ..IqlConfig::default() }, 11, 3, 10, 0).unwrap();
    let policy = |input: &PolicyInput<'_>| agent.act(input.observations);
    let mut ev3 = GymEvaluator::new(&id("Hopper-v5"), 11, 3, 3).unwrap();
    let r3 = ev3.evaluate(&policy, 4, 7).unwrap();
    let mut ev1 = GymEvaluator::new(&id("Hopper-v5"), 11, 3, 1).unwrap();
    let r1 = ev1.evaluate(&policy, 4, 7).unwrap();
    assert_eq!(r3.len(), 4);
    // Each episode has its own seed and env of the vector env, and the policy computes each
    // row alone: three side by side (slots refilled as episodes end) return exactly what one
    // at a time returns.
    assert_eq!(r3, r1);
    assert!(r3.iter().all(|r| r.is_finite() && *r > -100.0 && *r < 4000.0), "{r3:?}");
}

#[test]
fn unknown_env_discrete_actions_and_wrong_widths_are_named() {
    setup();
    let e = GymEvaluator::new(&id("NoSuchEnv-v9"), 11, 3, 1).err().unwrap().to_string();
    assert!(e.contains("NoSuchEnv-v9"), "{e}");
    let e = GymEvaluator::new(&id("CartPole-v1"), 4, 1, 1).err().unwrap();
    assert!(matches!(e, LearnError::ActionSpace(_)), "{e}");
    assert!(e.to_string().contains("Discrete"), "{e}");
    let e = GymEvaluator::new(&id("Hopper-v5"), 11, 6, 1).err().unwrap().to_string();
    assert!(e.contains("3 action dimensions") && e.contains("6"), "{e}");
}
