"""The install path a user takes: `pip wheel .`, then the wheel alone in a fresh virtual environment.

The wheel is built the way pip builds it (an isolated build environment that gets maturin and
CMake from the build-system requirements), tagged abi3 for every CPython >= 3.10, installed with
its `mujoco` extra from PyPI into a new venv that sees nothing of this checkout, and used from a
folder outside it: `import seabo`, `gymnasium.make("SEABO-Hopper", expert=...)`, `seabo --help`.
"""

import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import numpy as np, gymnasium as gym, seabo
assert seabo.__file__.startswith({prefix!r}), seabo.__file__   # the installed wheel, not the checkout
d = np.load("expert.npz")
env = gym.make("SEABO-Hopper", expert=(d["s"], d["a"], d["s2"]))
obs, _ = env.reset(seed=0)
rewards = []
for _ in range(20):
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert "env_reward" in info
    rewards.append(r)
    if term or trunc:
        break
assert all(0.0 < r <= 1.0 for r in rewards), rewards
print("ok", seabo.__version__, len(rewards))
"""


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """`pip wheel . --no-deps`: the one wheel of this checkout."""
    out = tmp_path_factory.mktemp("wheels")
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "CONDA_PREFIX")}
    p = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-w", str(out), "-q"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    wheels = list(out.glob("seabo-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def test_the_wheel_is_abi3_for_cpython_3_10_and_later(wheel):
    assert "-cp310-abi3-" in wheel.name, wheel.name
    names = zipfile.ZipFile(wheel).namelist()
    assert "seabo/_core.abi3.so" in names, [n for n in names if n.startswith("seabo/_core")]
    assert not any(n.startswith("seabo/_core.cpython") for n in names)


def test_the_wheel_alone_in_a_fresh_venv_makes_seabo_hopper_and_runs_the_cli(wheel, tmp_path, hopper_expert):
    home = tmp_path / "venv"
    venv.create(home, with_pip=True)
    py = home / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "CONDA_PREFIX")}
    env["PATH"] = f"{home / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    p = subprocess.run(
        [str(py), "-m", "pip", "install", "-q", f"{wheel}[mujoco]"], capture_output=True, text=True, env=env
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    work = tmp_path / "elsewhere"  # not the checkout: its python/ must not be importable
    work.mkdir()
    s, a, s2 = hopper_expert
    np.savez(work / "expert.npz", s=s, a=a, s2=s2)
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    ).stdout.strip()
    p = subprocess.run(
        [str(py), "-c", CHILD.format(prefix=site)], cwd=work, capture_output=True, text=True, env=env, timeout=300
    )
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.startswith("ok "), p.stdout
    for cmd in ([str(home / "bin" / "seabo"), "--help"], [str(py), "-m", "seabo", "--help"]):
        p = subprocess.run(cmd, cwd=work, capture_output=True, text=True, env=env, timeout=120)
        assert p.returncode == 0, p.stdout + p.stderr
        assert "annotate" in p.stdout and "train" in p.stdout and "sweep" in p.stdout, p.stdout
