//! The config round-trips through TOML and JSON and squashes as the paper says.

use seabo_core::{KeyMode, Metric, SeaboConfig, SearchBackend};

#[test]
fn defaults_are_the_papers() {
    let c = SeaboConfig::default();
    assert_eq!(c.alpha, 1.0);
    assert_eq!(c.beta, 0.5);
    assert_eq!(c.k, 1);
    assert_eq!(c.mode, KeyMode::Sas);
    assert_eq!(c.metric, Metric::Euclidean);
    assert!(c.divide_by_action_dim);
    assert_eq!(c.bias, 0.0);
    assert_eq!(c.backend, SearchBackend::Auto);
}

#[test]
fn round_trips_through_toml_and_json() {
    let c = SeaboConfig {
        alpha: 2.0,
        beta: 0.25,
        k: 3,
        mode: KeyMode::Ss,
        metric: Metric::Cosine,
        divide_by_action_dim: false,
        bias: 1.0,
        backend: SearchBackend::Brute,
        hnsw_m: 8,
        ..SeaboConfig::default()
    };
    let t = toml::to_string(&c).unwrap();
    assert!(t.contains("mode = \"ss\""), "{t}");
    assert_eq!(toml::from_str::<SeaboConfig>(&t).unwrap(), c);
    let j = serde_json::to_string(&c).unwrap();
    assert_eq!(serde_json::from_str::<SeaboConfig>(&j).unwrap(), c);
    // partial files take defaults for the rest; unknown keys are refused
    assert_eq!(toml::from_str::<SeaboConfig>("k = 2").unwrap(), SeaboConfig { k: 2, ..SeaboConfig::default() });
    assert!(toml::from_str::<SeaboConfig>("kk = 2").is_err());
}

#[test]
fn squash_formula() {
    let c = SeaboConfig { alpha: 2.0, beta: 0.5, bias: 1.0, ..SeaboConfig::default() };
    assert!((c.squash(3.0, 3) - (2.0 * (-0.5f64).exp() - 2.0)).abs() < 1e-15);
    let c = SeaboConfig { divide_by_action_dim: false, ..SeaboConfig::default() };
    assert!((c.squash(3.0, 3) - (-1.5f64).exp()).abs() < 1e-15);
}

#[test]
fn parses_names() {
    assert_eq!("SAS".parse::<KeyMode>().unwrap(), KeyMode::Sas);
    assert_eq!("l1".parse::<Metric>().unwrap(), Metric::Manhattan);
    assert_eq!("kiddo".parse::<SearchBackend>().unwrap(), SearchBackend::Kdtree);
    let e = "hamming".parse::<Metric>().unwrap_err().to_string();
    assert!(e.contains("euclidean"), "{e}");
}
