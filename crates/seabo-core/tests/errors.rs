//! Bad input gives an error naming the problem, never a panic.

use seabo_core::{ExpertIndex, KeyMode, Metric, SeaboConfig, SeaboError, Transitions};

fn expert() -> Vec<f64> {
    vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
}

#[test]
fn empty_expert() {
    let err = ExpertIndex::new(&[], 3, 1, SeaboConfig::default()).unwrap_err();
    assert_eq!(err, SeaboError::EmptyExpert);
}

#[test]
fn k_larger_than_expert() {
    let cfg = SeaboConfig { k: 3, ..SeaboConfig::default() };
    let err = ExpertIndex::new(&expert(), 3, 1, cfg).unwrap_err();
    assert_eq!(err, SeaboError::InvalidK { k: 3, expert_len: 2 });
    assert!(err.to_string().contains("between 1 and 2"));
}

#[test]
fn width_mismatch() {
    let index = ExpertIndex::new(&expert(), 3, 1, SeaboConfig::default()).unwrap();
    let err = index.distances(&[1.0, 2.0, 3.0, 4.0]).unwrap_err();
    assert!(matches!(err, SeaboError::Shape(_)), "{err}");
    let q = Transitions {
        observations: &[1.0, 2.0],
        actions: &[1.0],
        next_observations: &[1.0, 2.0],
        obs_dim: 2,
        action_dim: 1,
    };
    let err = index.rewards_for_transitions(&q).unwrap_err();
    assert_eq!(err, SeaboError::WidthMismatch { what: "query transitions' keys", expected: 3, found: 5 });
}

#[test]
fn non_finite_values() {
    let mut bad = expert();
    bad[4] = f64::NAN;
    let err = ExpertIndex::new(&bad, 3, 1, SeaboConfig::default()).unwrap_err();
    assert!(matches!(err, SeaboError::NonFinite { what: "expert keys", row: 1, col: 1, .. }), "{err}");
    let index = ExpertIndex::new(&expert(), 3, 1, SeaboConfig::default()).unwrap();
    let err = index.rewards(&[0.0, f64::INFINITY, 0.0]).unwrap_err();
    assert!(matches!(err, SeaboError::NonFinite { what: "query keys", row: 0, col: 1, .. }), "{err}");
    assert!(err.to_string().contains("inf"));
    // in a batch searched in parallel chunks, the first bad row is the one named
    let mut many = vec![0.5; 3 * 20_000];
    many[3 * 19_000] = f64::NAN;
    many[3 * 7_000 + 2] = f64::NEG_INFINITY;
    for _ in 0..5 {
        let err = index.distances(&many).unwrap_err();
        assert!(matches!(err, SeaboError::NonFinite { row: 7_000, col: 2, .. }), "{err}");
    }
    // transitions: the error names the array and its column, not the key's
    let (s, mut a, s2) = (vec![0.5; 2 * 9000], vec![0.5; 9000], vec![0.5; 2 * 9000]);
    a[8500] = f64::NAN;
    let t = Transitions { observations: &s, actions: &a, next_observations: &s2, obs_dim: 2, action_dim: 1 };
    let index = ExpertIndex::new(&vec![0.5; 5 * 4], 5, 1, SeaboConfig::default()).unwrap();
    let err = index.rewards_for_transitions(&t).unwrap_err();
    assert!(matches!(err, SeaboError::NonFinite { what: "actions", row: 8500, col: 0, .. }), "{err}");
    let mut s2_bad = s2.clone();
    s2_bad[2 * 10 + 1] = f64::INFINITY;
    let ok_actions = vec![0.5; 9000];
    let t = Transitions { next_observations: &s2_bad, actions: &ok_actions, ..t };
    let err = index.distances_for_transitions(&t).unwrap_err();
    assert!(matches!(err, SeaboError::NonFinite { what: "next_observations", row: 10, col: 1, .. }), "{err}");
}

#[test]
fn bad_alpha_beta_k() {
    for cfg in [
        SeaboConfig { alpha: 0.0, ..SeaboConfig::default() },
        SeaboConfig { alpha: -1.0, ..SeaboConfig::default() },
        SeaboConfig { beta: -0.1, ..SeaboConfig::default() },
        SeaboConfig { beta: f64::NAN, ..SeaboConfig::default() },
        SeaboConfig { k: 0, ..SeaboConfig::default() },
    ] {
        let err = ExpertIndex::new(&expert(), 3, 1, cfg).unwrap_err();
        assert!(matches!(err, SeaboError::InvalidConfig(_)), "{err}");
    }
}

#[test]
fn ragged_buffers() {
    let err = ExpertIndex::new(&[1.0; 7], 3, 1, SeaboConfig::default()).unwrap_err();
    assert!(matches!(err, SeaboError::Shape(_)));
    let t = Transitions {
        observations: &[1.0; 4],
        actions: &[1.0; 3],
        next_observations: &[1.0; 4],
        obs_dim: 2,
        action_dim: 1,
    };
    let err = ExpertIndex::from_transitions(&t, SeaboConfig::default()).unwrap_err();
    assert!(err.to_string().contains("2 observations but 3 actions"), "{err}");
}

#[test]
fn cosine_zero_vector() {
    let cfg = SeaboConfig { metric: Metric::Cosine, ..SeaboConfig::default() };
    let err = ExpertIndex::new(&[0.0, 0.0, 1.0, 1.0], 2, 1, cfg.clone()).unwrap_err();
    assert!(matches!(err, SeaboError::ZeroNorm { row: 0, .. }));
    let index = ExpertIndex::new(&[1.0, 0.0], 2, 1, cfg).unwrap();
    let err = index.distances(&[1.0, 1.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(err, SeaboError::ZeroNorm { what: "query keys", row: 1 }), "{err}");
}

#[test]
fn state_only_mode_needs_no_actions() {
    let cfg = SeaboConfig { mode: KeyMode::Ss, ..SeaboConfig::default() };
    let t = Transitions {
        observations: &[1.0, 2.0],
        actions: &[],
        next_observations: &[3.0, 4.0],
        obs_dim: 2,
        action_dim: 3,
    };
    let index = ExpertIndex::from_transitions(&t, cfg).unwrap();
    assert_eq!(index.width(), 4);
    assert_eq!(index.rewards_for_transitions(&t).unwrap(), vec![1.0]);
}
