//! Every backend agrees with a naive loop, for every mode, metric and k.

use proptest::prelude::*;
use seabo_core::{build_keys, ExpertIndex, KeyMode, Metric, SeaboConfig, SearchBackend, Transitions};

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
    let et = Transitions {
        observations: &expert.0,
        actions: &expert.1,
        next_observations: &expert.2,
        obs_dim,
        action_dim: act_dim,
    };
    let qt = Transitions {
        observations: &query.0,
        actions: &query.1,
        next_observations: &query.2,
        obs_dim,
        action_dim: act_dim,
    };
    for mode in MODES {
        let ek = build_keys(mode, &et).unwrap();
        let qk = build_keys(mode, &qt).unwrap();
        let width = ek.len() / (expert.0.len() / obs_dim);
        for metric in METRICS {
            let want = naive_kth(&ek, &qk, width, metric, k);
            for backend in [
                SearchBackend::Kdtree,
                SearchBackend::Balltree,
                SearchBackend::Brute,
                SearchBackend::Pca,
                SearchBackend::Auto,
            ] {
                if backend == SearchBackend::Pca && metric == Metric::Manhattan {
                    continue; // refused: see pca_refuses_manhattan
                }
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
    let mut q =
        (obs[(n - m) * obs_dim..].to_vec(), act[(n - m) * act_dim..].to_vec(), nobs[(n - m) * obs_dim..].to_vec());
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
    assert_eq!(index.backend(), SearchBackend::Brute);
    let d = index.distances(&expert[..width]).unwrap();
    assert!(d[0].abs() < 1e-12);
    let forced = SeaboConfig { backend: SearchBackend::Kdtree, ..SeaboConfig::default() };
    let err = ExpertIndex::new(&expert, width, 4, forced).unwrap_err();
    assert!(err.to_string().contains("at most 64"), "{err}");
}

/// Batch size does not change the answers: the brute force scans single queries exactly and
/// screens a batch of several rayon chunks with GEMM, the principal-axes screen serves both;
/// all agree with the naive loop.
#[test]
fn single_queries_and_large_batches_agree() {
    let (width, n_expert, n_query) = (25, 300, 4500);
    let value = |i: usize| ((i as f64) * 0.7311).sin() * 3.0 + ((i as f64) * 0.0137).cos();
    let expert: Vec<f64> = (0..n_expert * width).map(value).collect();
    let queries: Vec<f64> = (0..n_query * width).map(|i| value(i + 7_777_777)).collect();
    for backend in [SearchBackend::Brute, SearchBackend::Pca] {
        let cfg = SeaboConfig { backend, ..SeaboConfig::default() };
        let index = ExpertIndex::new(&expert, width, 3, cfg).unwrap();
        assert_eq!(index.backend(), backend);
        let batch = index.distances(&queries).unwrap();
        for i in (0..n_query).step_by(97) {
            let q = &queries[i * width..(i + 1) * width];
            let one = index.distances(q).unwrap()[0];
            let want = naive_kth(&expert, q, width, Metric::Euclidean, 1)[0];
            assert!((one - want).abs() <= 1e-9 * (1.0 + want), "{backend} row {i}: single {one}, naive {want}");
            assert!(
                (batch[i] - want).abs() <= 1e-9 * (1.0 + want),
                "{backend} row {i}: batch {}, naive {want}",
                batch[i]
            );
            let r = index.reward_one(q).unwrap();
            assert_eq!(r, index.rewards(q).unwrap()[0], "{backend} row {i}: reward_one");
        }
    }
}

/// A Hopper-like expert: one noisy trajectory around a low-dimensional periodic orbit in 25
/// dimensions (most variance on a few axes, as real sas keys), with an offset.
fn trajectory(n: usize, width: usize, phase: f64, noise: f64, seed: u64) -> Vec<f64> {
    let mut x = seed as f64 * 0.618 + 0.1;
    let mut rand = move || {
        x = (x * 9301.0 + 49297.0) % 233280.0;
        x / 233280.0 - 0.5
    };
    let mut out = Vec::with_capacity(n * width);
    for i in 0..n {
        let t = i as f64 * 0.07 + phase;
        for l in 0..width {
            let f = 1.0 + (l % 5) as f64;
            let amp = 3.0 / (1.0 + l as f64 * 0.4);
            out.push(2.0 + amp * (f * t + l as f64).sin() + 0.5 * amp * (0.5 * t).cos() + noise * rand());
        }
    }
    out
}

/// The principal-axes screen is exact on real-shaped keys: every distance equals a naive f64
/// scan to rounding (1e-12 relative), for k = 1 and k > 1, for batches (several rayon chunks)
/// and single queries, including queries on expert keys (distance 0) and far away; for an
/// expert whose scratch lists live on the stack (1000 keys), one on the heap (3000 keys), and
/// keys narrower than the screen's axes (width 7).
#[test]
fn pca_screen_is_exact_on_trajectory_keys() {
    for (len, width) in [(1000, 25), (3000, 25), (400, 7)] {
        let expert = trajectory(len, width, 0.0, 0.05, 1);
        let mut queries = trajectory(3000, width, 0.31, 0.4, 2);
        queries.extend_from_slice(&expert[..50 * width]);
        queries.extend(trajectory(50, width, 1.0, 0.1, 3).iter().map(|x| x * 4.0 - 9.0));
        let n = queries.len() / width;
        for k in [1, 4] {
            let want = naive_kth(&expert, &queries, width, Metric::Euclidean, k);
            let cfg = SeaboConfig { k, backend: SearchBackend::Pca, ..SeaboConfig::default() };
            let index = ExpertIndex::new(&expert, width, 3, cfg).unwrap();
            assert_eq!(index.backend(), SearchBackend::Pca);
            let batch = index.distances(&queries).unwrap();
            for i in 0..n {
                assert!(
                    (batch[i] - want[i]).abs() <= 1e-12 * (1.0 + want[i]),
                    "{len}x{width} k={k} row {i}: pca {}, naive {}",
                    batch[i],
                    want[i]
                );
            }
            for i in (0..n).step_by(37) {
                let one = index.distances(&queries[i * width..(i + 1) * width]).unwrap()[0];
                let ok = (one - want[i]).abs() <= 1e-12 * (1.0 + want[i]);
                assert!(ok, "{len}x{width} k={k} single row {i}: {one} vs {}", want[i]);
            }
        }
    }
    // auto picks the screen for such an expert (most variance on the leading axes)
    let expert = trajectory(1000, 25, 0.0, 0.05, 1);
    let index = ExpertIndex::new(&expert, 25, 3, SeaboConfig::default()).unwrap();
    assert_eq!(index.backend(), SearchBackend::Pca);
}

/// On isotropic random keys the bound prunes little: still exact when forced, and `auto`
/// takes the GEMM-screened brute force instead.
#[test]
fn pca_screen_is_exact_on_isotropic_keys_and_auto_avoids_it() {
    let width = 20;
    let mut x = 0.77f64;
    let mut rand = move || {
        x = (x * 9301.0 + 49297.0) % 233280.0;
        x / 233280.0 * 6.0 - 3.0
    };
    let expert: Vec<f64> = (0..700 * width).map(|_| rand()).collect();
    let queries: Vec<f64> = (0..400 * width).map(|_| rand()).collect();
    for k in [1, 2] {
        let want = naive_kth(&expert, &queries, width, Metric::Euclidean, k);
        let cfg = SeaboConfig { k, backend: SearchBackend::Pca, ..SeaboConfig::default() };
        let got = ExpertIndex::new(&expert, width, 2, cfg).unwrap().distances(&queries).unwrap();
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((g - w).abs() <= 1e-12 * (1.0 + w), "k={k} row {i}: {g} vs {w}");
        }
    }
    assert_eq!(ExpertIndex::new(&expert, width, 2, SeaboConfig::default()).unwrap().backend(), SearchBackend::Brute);
}

/// Keys too large for the f32 screen are searched exactly without it.
#[test]
fn pca_screen_handles_huge_keys() {
    let width = 12;
    let expert: Vec<f64> = trajectory(100, width, 0.0, 0.1, 5).iter().map(|x| x * 1e17).collect();
    let queries: Vec<f64> = trajectory(30, width, 0.2, 0.3, 6).iter().map(|x| x * 1e17).collect();
    let want = naive_kth(&expert, &queries, width, Metric::Euclidean, 1);
    let cfg = SeaboConfig { backend: SearchBackend::Pca, ..SeaboConfig::default() };
    let got = ExpertIndex::new(&expert, width, 2, cfg).unwrap().distances(&queries).unwrap();
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() <= 1e-12 * w.abs(), "{g} vs {w}");
    }
}

#[test]
fn every_exact_backend_answers_keys_beyond_f32() {
    let width = 12;
    for scale in [1e20, 1e40] {
        let expert: Vec<f64> = trajectory(100, width, 0.0, 0.1, 5).iter().map(|x| x * scale).collect();
        let mut queries: Vec<f64> = trajectory(30, width, 0.2, 0.3, 6).iter().map(|x| x * scale).collect();
        queries.extend_from_slice(&expert[..width]); // a query equal to an expert key: distance 0
        for k in [1, 2] {
            let want = naive_kth(&expert, &queries, width, Metric::Euclidean, k);
            for backend in [SearchBackend::Kdtree, SearchBackend::Balltree, SearchBackend::Brute, SearchBackend::Pca] {
                let cfg = SeaboConfig { k, backend, ..SeaboConfig::default() };
                let got = ExpertIndex::new(&expert, width, 2, cfg).unwrap().distances(&queries).unwrap();
                for (g, w) in got.iter().zip(&want) {
                    assert!((g - w).abs() <= 1e-12 * w.abs(), "{backend:?} k={k} at {scale:e}: {g} vs {w}");
                }
            }
        }
    }
    // squared distances that overflow f64: the k-th neighbour is at +inf (reward 0), not at 0
    let far: Vec<f64> = trajectory(40, width, 0.0, 0.1, 7).iter().map(|x| x * 1e160).collect();
    let queries: Vec<f64> = far.iter().map(|x| -x).collect();
    for backend in [SearchBackend::Kdtree, SearchBackend::Balltree, SearchBackend::Brute, SearchBackend::Pca] {
        let cfg = SeaboConfig { k: 2, backend, ..SeaboConfig::default() };
        let r = ExpertIndex::new(&far, width, 2, cfg).unwrap().rewards(&queries).unwrap();
        assert!(r.iter().all(|&r| r == 0.0), "{backend:?}: {r:?}");
    }
    // hnsw (f32 inside) neither panics nor returns NaN on keys past f32::MAX
    let huge: Vec<f64> = trajectory(60, width, 0.0, 0.1, 8).iter().map(|x| x * 1e39).collect();
    let cfg = SeaboConfig { backend: SearchBackend::Hnsw, ..SeaboConfig::default() };
    let d = ExpertIndex::new(&huge, width, 2, cfg).unwrap().distances(&huge).unwrap();
    assert!(d.iter().all(|d| !d.is_nan()), "{d:?}");
}

#[test]
fn auto_leaves_very_wide_keys_to_the_brute_force() {
    // the principal axes of 300-wide keys would cost an O(w^3) eigen-solve per build
    let wide = trajectory(100, 300, 0.0, 0.1, 9);
    let index = ExpertIndex::new(&wide, 300, 2, SeaboConfig::default()).unwrap();
    assert_eq!(index.backend(), SearchBackend::Brute);
    let narrow = trajectory(100, 25, 0.0, 0.1, 9);
    assert_eq!(ExpertIndex::new(&narrow, 25, 2, SeaboConfig::default()).unwrap().backend(), SearchBackend::Pca);
}

#[test]
fn cosine_handles_tiny_and_huge_rows() {
    let width = 4;
    let expert = vec![1.0, 2.0, 3.0, 4.0, -1.0, 0.5, 0.0, 2.0];
    for scale in [1e-200, 1e200] {
        let queries: Vec<f64> = expert.iter().map(|x| x * scale).collect();
        for backend in [SearchBackend::Kdtree, SearchBackend::Balltree, SearchBackend::Brute] {
            let cfg = SeaboConfig { metric: Metric::Cosine, backend, ..SeaboConfig::default() };
            let d = ExpertIndex::new(&expert, width, 2, cfg).unwrap().distances(&queries).unwrap();
            assert!(d.iter().all(|d| d.abs() < 1e-7), "{backend:?} at {scale:e}: {d:?}");
        }
    }
}

#[test]
fn pca_refuses_manhattan() {
    let expert = trajectory(50, 10, 0.0, 0.1, 7);
    let cfg = SeaboConfig { backend: SearchBackend::Pca, metric: Metric::Manhattan, ..SeaboConfig::default() };
    let err = ExpertIndex::new(&expert, 10, 2, cfg).unwrap_err();
    assert!(err.to_string().contains("manhattan"), "{err}");
}

/// Share of queries whose `hnsw` distance equals the exact one; asserts it never undercuts it.
fn recall(expert: &[f64], queries: &[f64], width: usize, metric: Metric, k: usize) -> f64 {
    let want = naive_kth(expert, queries, width, metric, k);
    let cfg = SeaboConfig { k, metric, backend: SearchBackend::Hnsw, ..SeaboConfig::default() };
    let index = ExpertIndex::new(expert, width, 3, cfg).unwrap();
    assert_eq!(index.backend(), SearchBackend::Hnsw);
    let got = index.distances(queries).unwrap();
    let mut hits = 0;
    for (g, w) in got.iter().zip(&want) {
        assert!(*g >= w - 1e-9 * (1.0 + w), "hnsw {g} below the exact {w}");
        hits += ((g - w).abs() <= 1e-9 * (1.0 + w)) as usize;
    }
    hits as f64 / want.len() as f64
}

/// The approximate backend finds the exact k-th neighbour for nearly every query, on
/// trajectory-shaped and on random keys, for each metric, and never reports a distance below
/// the exact one (each answer is the exact distance to a real expert key).
#[test]
fn hnsw_recall_against_brute_force() {
    let width = 25;
    let expert = trajectory(4000, width, 0.0, 0.05, 11);
    let queries = trajectory(600, width, 0.37, 0.4, 12);
    for metric in METRICS {
        for k in [1, 3] {
            let r = recall(&expert, &queries, width, metric, k);
            assert!(r >= 0.95, "trajectory keys, {metric} k={k}: recall {r}");
        }
    }
    let mut x = 0.5f64;
    let mut rand = move || {
        x = (x * 9301.0 + 49297.0) % 233280.0;
        x / 233280.0 * 2.0 - 1.0
    };
    let (w, n) = (12, 3000);
    let expert: Vec<f64> = (0..n * w).map(|_| rand()).collect();
    let queries: Vec<f64> = (0..500 * w).map(|_| rand()).collect();
    let r = recall(&expert, &queries, w, Metric::Euclidean, 1);
    assert!(r >= 0.9, "random keys: recall {r}");
    // an expert smaller than ef_search and k: every key is a candidate, so it is exact
    assert_eq!(recall(&expert[..5 * w], &queries, w, Metric::Euclidean, 5), 1.0);
}

/// `auto` resolves to an exact backend whatever the shape, metric or expert size.
#[test]
fn auto_never_picks_hnsw() {
    for (n, width) in [(1, 3), (40, 25), (1000, 25), (3000, 80), (5000, 6)] {
        let expert = trajectory(n, width, 0.0, 0.2, 13);
        for metric in METRICS {
            let cfg = SeaboConfig { metric, ..SeaboConfig::default() };
            let backend = ExpertIndex::new(&expert, width, 2, cfg).unwrap().backend();
            assert_ne!(backend, SearchBackend::Hnsw, "n={n} width={width} {metric}");
            assert_ne!(backend, SearchBackend::Auto);
        }
    }
}

/// Rewards and distances of transitions (keys built chunk by chunk inside the search) equal
/// those of the key matrix `build_keys` makes, bit for bit, in every mode, across many chunks.
#[test]
fn transitions_and_their_key_matrix_agree() {
    let (n, od, ad) = (9000, 11, 3);
    let wave = |len: usize, f: f64| -> Vec<f64> { (0..len).map(|i| (i as f64 * f).sin() * 2.0).collect() };
    let (obs, act, next) = (wave(n * od, 0.013), wave(n * ad, 0.071), wave(n * od, 0.017));
    let t = Transitions { observations: &obs, actions: &act, next_observations: &next, obs_dim: od, action_dim: ad };
    let e = Transitions {
        observations: &obs[..300 * od],
        actions: &act[..300 * ad],
        next_observations: &next[..300 * od],
        ..t
    };
    for mode in [KeyMode::Sas, KeyMode::Sa, KeyMode::Ss] {
        let index = ExpertIndex::from_transitions(&e, SeaboConfig { mode, ..SeaboConfig::default() }).unwrap();
        let keys = build_keys(mode, &t).unwrap();
        assert_eq!(index.rewards_for_transitions(&t).unwrap(), index.rewards(&keys).unwrap(), "{mode:?}");
        assert_eq!(index.distances_for_transitions(&t).unwrap(), index.distances(&keys).unwrap(), "{mode:?}");
    }
}

/// Distances of `backend` against the brute force's, to 1e-12 relative, for every metric.
fn check_against_brute(expert: &[f64], queries: &[f64], width: usize, k: usize) {
    for metric in METRICS {
        let distances = |backend| {
            let cfg = SeaboConfig { k, metric, backend, ..SeaboConfig::default() };
            let index = ExpertIndex::new(expert, width, 2, cfg).unwrap();
            assert_eq!(index.backend(), backend);
            index.distances(queries).unwrap()
        };
        let (got, want) = (distances(SearchBackend::Balltree), distances(SearchBackend::Brute));
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((g - w).abs() <= 1e-12 * (1.0 + w.abs()), "balltree {metric} k={k} row {i}: {g}, brute {w}");
        }
    }
}

/// (width, k, expert, queries): experts of up to 700 keys (a tree several levels deep), with
/// a coarse grid of values (none zero, so cosine has no zero row) so keys repeat and distances tie.
fn tree_case() -> impl Strategy<Value = (usize, usize, Vec<f64>, Vec<f64>)> {
    (1usize..30, 1usize..700, 1usize..120, 1usize..6, 1usize..4).prop_flat_map(|(w, ne, nq, k, grid)| {
        let value = (-8i32..8).prop_map(move |v| (v as f64 + 0.5) / grid as f64); // never a zero row (cosine)
        (Just(w), Just(k.min(ne)), prop::collection::vec(value.clone(), ne * w), prop::collection::vec(value, nq * w))
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn balltree_matches_brute_force((width, k, expert, queries) in tree_case()) {
        check_against_brute(&expert, &queries, width, k);
    }
}

/// On trajectory-shaped keys (a deep tree that prunes) and wide keys past the KD-tree's limit,
/// the ball tree equals the brute force, for queries on expert keys, near and far from them.
#[test]
fn balltree_is_exact_on_trajectory_and_wide_keys() {
    for (len, width) in [(3000, 25), (500, 80)] {
        let expert = trajectory(len, width, 0.0, 0.05, 21);
        let mut queries = trajectory(400, width, 0.31, 0.4, 22);
        queries.extend_from_slice(&expert[..40 * width]);
        queries.extend(trajectory(40, width, 1.0, 0.1, 23).iter().map(|x| x * 4.0 - 9.0));
        for k in [1, 4] {
            check_against_brute(&expert, &queries, width, k);
        }
    }
    // an expert of one key repeated: one unsplittable ball of radius 0
    let same: Vec<f64> = [0.5, -1.0, 2.0].repeat(100);
    check_against_brute(&same, &[0.5, -1.0, 2.0, 3.0, 3.0, 3.0], 3, 7);
}

#[test]
fn balltree_name_parses_and_prints() {
    assert_eq!("ball-tree".parse::<SearchBackend>().unwrap(), SearchBackend::Balltree);
    assert_eq!(SearchBackend::Balltree.to_string(), "balltree");
    let err = "balltrees".parse::<SearchBackend>().unwrap_err();
    assert!(err.to_string().contains("one of auto, kdtree, balltree, brute"), "{err}");
}
