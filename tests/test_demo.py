"""The README's main command, small: make data, relabel it with SEABO, read it back with Minari."""

import os
import subprocess
import sys

import numpy as np


def test_demo_end_to_end(tmp_path):
    env = dict(os.environ, MINARI_DATASETS_PATH=str(tmp_path))
    out = subprocess.run([sys.executable, "-m", "seabo.demo", "--root", str(tmp_path), "--episodes", "6"],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    import minari

    os.environ["MINARI_DATASETS_PATH"] = str(tmp_path)
    try:
        labeled = minari.load_dataset("seabo-demo/hopper/mixed-seabo-v0")
        source = minari.load_dataset("seabo-demo/hopper/mixed-v0")
    finally:
        del os.environ["MINARI_DATASETS_PATH"]
    assert labeled.total_episodes == source.total_episodes == 6
    for a, b in zip(labeled.iterate_episodes(), source.iterate_episodes()):
        np.testing.assert_array_equal(a.observations, b.observations)
        assert np.all((a.rewards > 0) & (a.rewards <= 1.0))
        assert not np.allclose(a.rewards, b.rewards)
