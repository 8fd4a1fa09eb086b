//! Every backend agrees with a naive loop, for every mode, metric and k.

use proptest::prelude::*;
use seabo_core::{build_keys, Backend, ExpertIndex, KeyMode, Metric, SeaboConfig, Transitions};

fn naive_kth(expert: &[f64], queries: &[f64], width: usize, metric: Metric, k: usize) -> Vec<f64> {
    queries
        .chunks(width)
        .map(|q| {
            let mut d: Vec<f64> = expert
                .chunks(width)
                .map(|e| match metric {
                    Metric::Euclidean => q.iter().zip(e).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt(),
                    Metric::Manhattan => q.iter().zip(e).map(|(a, b)| (a - b).abs()).sum(),
                    Metric::Cosine => {
                        let dot: f64 = q.iter().zip(e).map(|(a, b)| a * b).sum();
                        let nq = q.iter().map(|a| a * a).sum::<f64>().sqrt();
                        let ne = e.iter().map(|a| a * a).sum::<f64>().sqrt();
                        1.0 - dot / (nq * ne)
                    }
                })
                .collect();
            d.sort_by(|a, b| a.partial_cmp(b).unwrap());
            d[k - 1]
        })
        .collect()
}

const METRICS: [Metric; 3] = [Metric::Euclidean, Metric::Manhattan, Metric::Cosine];
const MODES: [KeyMode; 3] = [KeyMode::Sas, KeyMode::Sa, KeyMode::Ss];

/// Random transitions: `n` rows, values in a range with an offset so centring matters.
fn transitions(n: usize, obs_dim: usize, act_dim: usize) -> impl Strategy<Value = Data> {
    (
        prop::collection::vec(-3.0..5.0f64, n * obs_dim),
        prop::collection::vec(-1.0..1.0f64, n * act_dim),
        prop::collection::vec(-3.0..5.0f64, n * obs_dim),
    )
}

fn check_all(obs_dim: usize, act_dim: usize, expert: &Data, query: &Data, k: usize) {
    let et = Transitions { observations: &expert.0, actions: &expert.1, next_observations: &expert.2, obs_dim, action_dim: act_dim };
    let qt = Transitions { observations: &query.0, actions: &query.1, next_observations: &query.2, obs_dim, action_dim: act_dim };
    for mode in MODES {
        let ek = build_keys(mode, &et).unwrap();
        let qk = build_keys(mode, &qt).unwrap();
        let width = ek.len() / (expert.0.len() / obs_dim);
        for metric in METRICS {
            let want = naive_kth(&ek, &qk, width, metric, k);
            for backend in [Backend::Kdtree, Backend::Brute, Backend::Auto] {
                let cfg = SeaboConfig { k, mode, metric, backend, ..SeaboConfig::default() };
                let index = ExpertIndex::from_transitions(&et, cfg.clone()).unwrap();
                let got = index.distances(&qk).unwrap();
                for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-9 * (1.0 + w.abs()),
                        "{backend} {metric} {mode} k={k} row {i}: got {g}, naive {w}"
                    );
                }
                let rewards = index.rewards_for_transitions(&qt).unwrap();
                for (r, w) in rewards.iter().zip(&want) {
                    let expected = (-0.5 * w / act_dim as f64).exp();
                    assert!((r - expected).abs() <= 1e-9, "{backend} reward {r} vs {expected}");
                }
            }
        }
    }
}

type Data = (Vec<f64>, Vec<f64>, Vec<f64>);

/// (obs_dim, act_dim, k, expert, queries)
fn case() -> impl Strategy<Value = (usize, usize, usize, Data, Data)> {
    (1usize..9, 1usize..4, 1usize..60, 1usize..90, 0usize..4).prop_flat_map(|(od, ad, ne, nq, kp)| {
        (Just(od), Just(ad), Just(1 + kp.min(ne - 1)), transitions(ne, od, ad), transitions(nq, od, ad))
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn backends_match_naive_loop((obs_dim, act_dim, k, expert, query) in case()) {
        check_all(obs_dim, act_dim, &expert, &query, k);
    }
}

/// Queries that duplicate expert rows and experts larger than one GEMM tile.
#[test]
fn exact_hits_ties_and_multiple_tiles() {
    let (obs_dim, act_dim, n) = (5, 2, 2600);
    let mut x = 0.123f64;
    let mut next = || {
        x = (x * 9301.0 + 49297.0) % 233280.0;
        x / 233280.0 * 10.0 - 5.0
    };
    let obs: Vec<f64> = (0..n * obs_dim).map(|_| next()).collect();
    let act: Vec<f64> = (0..n * act_dim).map(|_| next()).collect();
    let nobs: Vec<f64> = (0..n * obs_dim).map(|_| next()).collect();
    let expert = (obs.clone(), act.clone(), nobs.clone());
    // queries: the last 300 expert rows themselves (distance 0) plus 300 fresh ones
    let m = 80;
    let mut q = (obs[(n - m) * obs_dim..].to_vec(), act[(n - m) * act_dim..].to_vec(), nobs[(n - m) * obs_dim..].to_vec());
    q.0.extend((0..m * obs_dim).map(|_| next()));
    q.1.extend((0..m * act_dim).map(|_| next()));
    q.2.extend((0..m * obs_dim).map(|_| next()));
    for k in [1, 3] {
        check_all(obs_dim, act_dim, &expert, &q, k);
    }
}

/// Widths past the KD-tree's limit fall back to brute force under `auto`.
#[test]
fn wide_keys_use_brute_force() {
    let width = 80;
    let expert: Vec<f64> = (0..width * 10).map(|i| (i as f64 * 0.37).sin()).collect();
    let index = ExpertIndex::new(&expert, width, 4, SeaboConfig::default()).unwrap();
    assert_eq!(index.backend(), Backend::Brute);
    let d = index.distances(&expert[..width]).unwrap();
    assert!(d[0].abs() < 1e-12);
    let forced = SeaboConfig { backend: Backend::Kdtree, ..SeaboConfig::default() };
    let err = ExpertIndex::new(&expert, width, 4, forced).unwrap_err();
    assert!(err.to_string().contains("at most 64"), "{err}");
}

/// Batch size does not change the answers: the brute force scans single queries exactly and
/// screens a batch of several rayon chunks with GEMM; both agree with the naive loop.
#[test]
fn single_queries_and_large_batches_agree() {
    let (width, n_expert, n_query) = (25, 300, 4500);
    let value = |i: usize| ((i as f64) * 0.7311).sin() * 3.0 + ((i as f64) * 0.0137).cos();
    let expert: Vec<f64> = (0..n_expert * width).map(value).collect();
    let queries: Vec<f64> = (0..n_query * width).map(|i| value(i + 7_777_777)).collect();
    let index = ExpertIndex::new(&expert, width, 3, SeaboConfig::default()).unwrap();
    assert_eq!(index.backend(), Backend::Brute);
    let batch = index.distances(&queries).unwrap();
    for i in (0..n_query).step_by(97) {
        let q = &queries[i * width..(i + 1) * width];
        let one = index.distances(q).unwrap()[0];
        let want = naive_kth(&expert, q, width, Metric::Euclidean, 1)[0];
        assert!((one - want).abs() <= 1e-9 * (1.0 + want), "row {i}: single {one}, naive {want}");
        assert!((batch[i] - want).abs() <= 1e-9 * (1.0 + want), "row {i}: batch {}, naive {want}", batch[i]);
    }
}
