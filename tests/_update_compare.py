"""The comparison of one Rust update (a `*_update` example's JSON output) with its PyTorch
transcription's, shared by tests/test_cql_torch.py and tests/test_demodice_torch.py."""

import numpy as np


def assert_matches(rust, stats, state, label, stat_names):
    """Every statistic of `stat_names` and every tensor of `rust` within 1e-5 of torch's
    (relative above 1), and each tensor within 2e-4 of its largest magnitude (the Adam moments
    of small gradients are small)."""
    for k in stat_names:
        assert k in rust["stats"], f"{label}: no {k} among {sorted(rust['stats'])}"
        assert abs(rust["stats"][k] - stats[k]) <= 1e-5 * max(1.0, abs(stats[k])), f"{label} {k}"
    got = {e["name"]: e for e in rust["state"]}
    want = {e["name"]: e for e in state}
    assert sorted(got) == sorted(want), f"{label}: tensor names differ"
    for k, w in want.items():
        assert got[k]["shape"] == w["shape"], f"{label} {k}: shape {got[k]['shape']}, torch {w['shape']}"
        g, w = np.asarray(got[k]["values"]), np.asarray(w["values"])
        err = np.abs(g - w) / np.maximum(1.0, np.abs(w))
        i = err.argmax()
        assert err[i] <= 1e-5, f"{label} {k}: {err[i]:.2e} at {i} ({g[i]} vs {w[i]})"
        assert np.abs(g - w).max() <= 2e-4 * np.abs(w).max(), f"{label} {k}: off by more than 2e-4 of its scale"
