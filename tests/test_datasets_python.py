"""seabo.datasets (annotate, load_dataset) and the `seabo` console entry point, through
seabo._core: the same Rust pipeline as the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from _seabo_cli import SHARED, copy_shared, seabo_reference

pytestmark = pytest.mark.skipif(not SHARED.exists(), reason="needs ../shared/minari")

EXPERT = "seabo-bench/hopper/expert-v0"


def _core_has_datasets():
    try:
        from seabo import _core
    except ImportError:
        return False
    return hasattr(_core, "_annotate_dataset") and hasattr(_core, "_cli_main")


needs_core = pytest.mark.skipif(not _core_has_datasets(), reason="seabo._core built without datasets.rs (register it in seabo-py)")


@needs_core
def test_load_dataset_annotates_once_and_reuses(tmp_path, monkeypatch):
    root = copy_shared(tmp_path, ids=("expert-v0",))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    import minari

    import seabo.datasets as sd

    ds = sd.load_dataset(EXPERT, expert="self", expert_episodes=2, beta=1.0, progress=False)
    assert isinstance(ds, minari.MinariDataset)
    out_id = sd.derived_id(EXPERT, "self", expert_episodes=2, beta=1.0)
    assert ds.spec.dataset_id == out_id
    meta_file = root / out_id / "data" / "metadata.json"
    stamp = meta_file.stat().st_mtime_ns
    again = sd.load_dataset(EXPERT, expert="self", expert_episodes=2, beta=1.0, progress=False)
    assert meta_file.stat().st_mtime_ns == stamp, "the same config must reuse the annotated dataset"
    assert again.total_steps == ds.total_steps
    other = sd.derived_id(EXPERT, "self", expert_episodes=2, beta=0.5)
    assert other != out_id
    src = minari.load_dataset(EXPERT)
    best = sorted(range(src.total_episodes), key=lambda i: -src[i].rewards.sum())[:2]
    want = seabo_reference([src[i] for i in best], src.iterate_episodes(), beta=1.0)
    for w, e in zip(want, ds.iterate_episodes()):
        np.testing.assert_allclose(e.rewards, w, rtol=1e-10, atol=1e-12)
    with pytest.raises(TypeError, match="unknown SEABO config"):
        sd.load_dataset(EXPERT, expert="self", gamma=3)


@needs_core
def test_annotate_errors_are_python_exceptions(tmp_path, monkeypatch):
    root = copy_shared(tmp_path, ids=("expert-v0",))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    import seabo.datasets as sd

    rep = sd.annotate(EXPERT, expert=EXPERT, out_id="seabo-bench/hopper/x-v0", progress=False, mode="ss")
    assert rep["config"]["mode"] == "ss" and rep["expert"]["episode_ids"] == [80]
    with pytest.raises(FileExistsError, match="already exists"):
        sd.annotate(EXPERT, expert=EXPERT, out_id="seabo-bench/hopper/x-v0", progress=False)
    with pytest.raises(FileNotFoundError, match="not found"):
        sd.annotate("nope/nope-v0", expert=EXPERT, out_id="seabo-bench/hopper/y-v0", progress=False)
    with pytest.raises(ValueError, match="k must be"):
        sd.annotate(EXPERT, expert=EXPERT, out_id="seabo-bench/hopper/y-v0", progress=False, k=0)


@needs_core
def test_console_entry_point_runs_the_rust_cli(tmp_path):
    root = copy_shared(tmp_path, ids=("expert-v0",))
    code = "import sys; from seabo.cli import main; sys.exit(main(sys.argv[1:]))"
    p = subprocess.run([sys.executable, "-c", code, "info", EXPERT, "--json"], capture_output=True, text=True,
                       env={**__import__("os").environ, "MINARI_DATASETS_PATH": str(root)})
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["episodes"] == 103
    p = subprocess.run([sys.executable, "-c", code, "info", "nope/nope-v0"], capture_output=True, text=True,
                       env={**__import__("os").environ, "MINARI_DATASETS_PATH": str(root)})
    assert p.returncode == 1 and "not found" in p.stderr
