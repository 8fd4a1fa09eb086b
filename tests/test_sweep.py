"""`seabo sweep` on a real local Ray cluster: a tiny grid (2 datasets x 2 methods x 2 seeds,
short IQL runs on the shared Hopper data), stopped with Ctrl-C and killed with SIGKILL while runs
are in flight, then rerun: every run completes, none runs twice (finished runs are skipped,
their result.json untouched; stopped ones resume from their checkpoints). Bad sweep files fail
before anything starts."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _seabo_cli import copy_shared

sweep = pytest.importorskip("seabo.sweep")
ray = pytest.importorskip("ray", reason='seabo sweep needs Ray: pip install "seabo[sweep]"')

STEPS = 1500

SPEC = f"""
name = "tiny"
seeds = 2
datasets = ["seabo-bench/hopper/medium-v0", "seabo-bench/hopper/mixed-v0"]
threads_per_run = 1

[train]
steps = {STEPS}
hidden_size = 32
batch_size = 64
checkpoint_every = 100
log_every = 50
eval_every = 0          # one evaluation, at the end
eval_episodes = 1

[methods.iql]

[methods.iql-seabo]
expert = "seabo-bench/hopper/expert-v0"
"""


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return copy_shared(tmp_path_factory.mktemp("sweep"), ids=("expert-v0", "medium-v0", "mixed-v0"))


@pytest.fixture
def env(root, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    monkeypatch.setenv("VIRTUAL_ENV", sys.prefix)
    return dict(os.environ)


def _spec(**changes):
    import tomllib

    spec = tomllib.loads(SPEC)
    for k, v in changes.items():
        spec[k] = v
    return spec


def _state(sw):
    """run name -> (has result.json, has checkpoint) for every run directory so far."""
    out = {}
    for rd in sorted((sw / "runs").glob("*/*/*")):
        out[str(rd.relative_to(sw))] = ((rd / "result.json").exists(), sweep._has_checkpoint(rd))
    return out


def _driver(sw, spec_file, env):
    """`seabo sweep` in a process (and process group) of its own, with Python's SIGINT handler
    (a shell's background job would inherit SIGINT ignored)."""
    code = (
        "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "from seabo.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code, "sweep", str(spec_file), "--out", str(sw), "--quiet"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def _wait_mid_sweep(proc, sw, timeout=240):
    """Until at least one run has finished and another holds a checkpoint but no result."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        st = _state(sw) if (sw / "runs").exists() else {}
        if any(r for r, _ in st.values()) and any(c and not r for r, c in st.values()):
            return st
        if proc.poll() is not None:
            pytest.fail("the sweep ended before it could be interrupted:\n" + proc.stdout.read())
        time.sleep(0.05)
    pytest.fail("no run got to a checkpoint in time")


def _digest(p):
    return hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns


def test_sweep_interrupted_killed_and_resumed(env, tmp_path):
    spec_file = tmp_path / "tiny.toml"
    spec_file.write_text(SPEC)
    sw = tmp_path / "sw"
    groups = []
    try:
        # 1. Ctrl-C while runs are in flight: the driver cancels the Ray tasks, each run saves a
        # checkpoint (the Rust trainer sees the KeyboardInterrupt Ray raises in its worker).
        for attempt in (1, 2, 3):
            proc = _driver(sw, spec_file, env)
            groups.append(proc.pid)
            before = _wait_mid_sweep(proc, sw)
            in_flight = {r for r, (done, ck) in before.items() if ck and not done}
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=120)
            # Ray's core worker can abort on a cancel that races a task's completion ("An
            # unexpected system state has occurred ... Tried to complete task that was not
            # pending"): its own bug, not the sweep's; the runs stay resumable, so try once more
            # Seen once too: the driver died of the signal itself (return code -2) and printed
            # nothing, so the signal met its default disposition rather than Python's handler
            # (not reproduced in isolation; twice in a row on a loaded machine); the runs stay
            # resumable, which phase 2 checks.
            ray_abort = "An unexpected system state has occurred" in out
            died_of_sigint = proc.returncode == -signal.SIGINT and not out.strip()
            if attempt < 3 and proc.returncode != 130 and (ray_abort or died_of_sigint):
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                continue
            break
        assert proc.returncode == 130, out
        assert "rerun the same command to resume" in out
        after = _state(sw)
        for r in in_flight:
            assert after[r][1], f"{r} was in flight and has no checkpoint after Ctrl-C"
        stopped = {r for r, (done, ck) in after.items() if ck and not done}

        # 2. SIGKILL the driver (no chance to clean up) mid-sweep.
        proc = _driver(sw, spec_file, env)
        groups.append(proc.pid)
        _wait_mid_sweep(proc, sw)
        time.sleep(0.3)
        tree = _descendants(proc.pid)  # its local Ray cluster: raylet, workers, agents
        proc.kill()
        proc.wait(timeout=30)
        for pid in tree:  # kill them too (as a lost machine would), so none finishes a run on its own
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        time.sleep(1.0)

        killed = _state(sw)
        finished = {r: _digest(sw / r / "result.json") for r, (done, _) in killed.items() if done}
        assert finished
        killed = {r for r, (done, ck) in killed.items() if ck and not done}
        tries = {r: len((sw / r / "attempts.jsonl").read_text().splitlines()) for r in finished}

        # a driver that saw its workers die wrote error.txt into their runs (this one was killed
        # first): stand in for it, the resumed runs must not keep a stale error
        for r in killed:
            (sw / r / "error.txt").write_text("WorkerCrashedError: the worker died unexpectedly\n")

        # 3. Rerun to the end, in-process.
        res = sweep.sweep(spec_file, out=sw, progress=False)
    finally:
        for pgid in groups:  # Ray agents a killed driver leaves behind
            try:
                os.killpg(pgid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    assert not res.failed, res.failed
    assert not list(sw.rglob("error.txt"))
    assert res.skipped == len(finished)
    assert len(res.runs) == 8
    grid = json.loads((sw / "sweep.json").read_text())["points"]
    assert len(grid) == 8 and {p["seed"] for p in grid} == {0, 1}
    resumed = 0
    for p in grid:
        rd = sw / p["name"]
        result = json.loads((rd / "result.json").read_text())
        assert result["steps"] == STEPS and result["point"]["name"] == p["name"]
        assert result["last_eval"]["step"] == STEPS and result["last_eval"]["episodes"] == 1
        point = json.loads((rd / "point.json").read_text())
        assert point["flags"]["seed"] == p["seed"] and (point["expert"] is not None) == (p["method"] == "iql-seabo")
        attempts = [json.loads(l) for l in (rd / "attempts.jsonl").read_text().splitlines()]
        if p["name"] in finished:  # finished before the rerun: untouched, one attempt
            assert _digest(rd / "result.json") == finished[p["name"]]
            assert len(attempts) == tries[p["name"]], attempts  # not started again
        # a run stopped (Ctrl-C) or killed after a checkpoint goes on from it
        if p["name"] in killed:
            assert attempts[-1]["resume"], attempts
        if p["name"] in stopped:
            assert attempts[1]["resume"], attempts
        resumed += sum(a["resume"] for a in attempts)
        lines = [json.loads(l) for l in (rd / "metrics.jsonl").read_text().splitlines()]
        steps = [l["step"] for l in lines if l["kind"] == "train"]
        assert steps == list(range(50, STEPS + 1, 50)), steps  # each step logged once
        assert [l["step"] for l in lines if l["kind"] == "eval"] == [STEPS]
    assert resumed >= 1 or not (killed or stopped)
    # a third call has nothing to do and starts no Ray
    again = sweep.sweep(spec_file, out=sw, progress=False)
    assert again.skipped == 8 and not ray.is_initialized()

    # the report reads the sweep: 2 datasets x 2 methods, 2 seeds each
    from seabo.report import report

    rep = report(sw, reps=500, plots=False)
    cells = {(t["dataset"], t["method"]): t["n"] for t in rep["table"]}
    assert cells == {(d, m): 2 for d in ("hopper-medium-v0", "hopper-mixed-v0") for m in ("iql", "iql-seabo")}
    assert [(p["x"], p["y"]) for p in rep["probability_of_improvement"]] == [("iql-seabo", "iql")]


def test_a_run_killed_before_its_first_checkpoint_starts_over(env, tmp_path):
    """A run directory holding a started run but no checkpoint (its worker was killed before
    the first one) cannot be resumed: `run_point` (what each Ray task calls; here without Ray)
    starts it over instead of failing on "already holds a run"."""
    import seabo

    points = sweep.expand(_spec(seeds=1, datasets=["seabo-bench/hopper/medium-v0"]))
    p = next(q for q in points if q["name"].endswith("/iql/seed0"))
    p = {**p, "flags": {**p["flags"], "steps": 300}}
    rd = tmp_path / p["name"]
    seabo.train(p["dataset"], out=rd, quiet=True, **p["flags"])
    for name in ("checkpoint.safetensors", "result.json"):
        (rd / name).unlink(missing_ok=True)
    assert (rd / "run.json").exists() and not sweep._has_checkpoint(rd)

    res = sweep.run_point(str(rd), p)
    assert res["steps"] == 300
    assert (rd / "result.json").exists() and sweep._has_checkpoint(rd)
    attempts = [json.loads(line) for line in (rd / "attempts.jsonl").read_text().splitlines()]
    assert [a["resume"] for a in attempts] == [False]
    steps = [
        r["step"] for r in map(json.loads, (rd / "metrics.jsonl").read_text().splitlines()) if r["kind"] == "train"
    ]
    assert steps == sorted(set(steps)) and steps[-1] == 300  # one run's log, not two


def test_bad_sweep_files_fail_before_anything_starts(env, tmp_path, capsys, monkeypatch):
    out = tmp_path / "never"
    cases = [
        (_spec(epochs=3), "unknown sweep field.*epochs"),
        (_spec(train={"steps": 10, "stepz": 5}), r"\[train\]: unknown field `stepz`"),
        (_spec(datasets=["seabo-bench/hopper/medium-v0", "seabo-bench/hopper/nosuch-v0"]), "nosuch-v0.*not found"),
        (_spec(methods={"s": {"expert": "seabo-bench/hopper/nosuch-v0"}}), "nosuch-v0.*not found"),
        (_spec(methods={"s": {"rewards": "seabo"}}), "names an `expert`"),
        (_spec(methods={"s": {"out": "x"}}), "set by the sweep itself"),
        (_spec(grid={"beta": 0.5}), "non-empty list"),
        (_spec(grid={"betaa": [0.5, 1.0]}), "unknown field `betaa`"),
        (_spec(seeds=[0, 0]), "duplicates"),
        (_spec(methods={}), "at least one method"),
    ]
    for spec, msg in cases:
        with pytest.raises(sweep.SweepError, match=msg):
            sweep.sweep(spec, out=out, progress=False)
    assert not out.exists() and not ray.is_initialized()

    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.replace("hidden_size = 32", "hiden_size = 32"))
    from seabo.cli import main

    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unknown field `hiden_size` (did you mean `hidden_size`?)" in err
    bad.write_text("this is = = not toml")
    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert not out.exists()

    # a dry run lists the grid and writes only sweep.json
    good = tmp_path / "good.toml"
    good.write_text(SPEC)
    assert main(["sweep", str(good), "--out", str(out), "--dry-run"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert len(listed) == 8 and listed[0].endswith("to run")
    assert sorted(p.name for p in out.iterdir()) == ["sweep.json"]

    # without Ray: what to install
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ModuleNotFoundError, match=r'pip install "seabo\[sweep\]"'):
        sweep.sweep(good, out=tmp_path / "noray", progress=False)
    assert not (tmp_path / "noray").exists()


def test_values_of_the_wrong_type_fail_before_anything_starts(env, tmp_path, capsys):
    """Every field is checked against the type of value it takes, and the error names the
    field, where it is and the type (a string for `steps` once ended in a traceback from the
    progress bar's int())."""
    out = tmp_path / "never"
    medium = "seabo-bench/hopper/medium-v0"
    cases = [
        (_spec(train={"steps": "many"}), 'train.steps must be a non-negative integer, got "many"'),
        (_spec(train={"steps": 1e5}), "train.steps must be a non-negative integer, got 100000.0"),
        (_spec(train={"steps": -5}), "train.steps must be a non-negative integer, got -5"),
        (_spec(train={"normalize_states": "yes"}), 'train.normalize_states must be true or false, got "yes"'),
        (_spec(train={"beta": "high"}), 'train.beta must be a number, got "high"'),
        (_spec(train={"algo": 1}), "train.algo must be one of iql, td3bc, .*, got 1"),
        (_spec(train={"hidden_size": True}), "train.hidden_size must be a non-negative integer, got true"),
        (_spec(train={"set": 3}), "train.set must be a table"),
        (_spec(methods={"iql": {"expectile": [0.7]}}), r"methods.iql.expectile must be a number, got \[0.7\]"),
        (
            _spec(methods={"iql": {"rewards": 1}}),
            'methods.iql.rewards must be one of "dataset", "seabo", "demonstrations", got 1',
        ),
        (_spec(methods={"iql": 3}), r"methods.iql must be a table \(\[methods.iql\]\), got 3"),
        (_spec(datasets=[{"id": medium, "eval_episodes": 1.5}]), r"datasets\[0\].eval_episodes must be a non-negative"),
        (_spec(datasets=[medium, {"id": medium, "label": 2}]), r"datasets\[1\].label must be a string, got 2"),
        (_spec(datasets=[medium, {"id": 5}]), r"datasets\[1\] must be a string or a table with a string `id`, got"),
        (_spec(grid={"batch_size": [64, "big"]}), r'grid.batch_size\[1\] must be a non-negative integer, got "big"'),
        (_spec(grid={"key_leaves": ["all", ["observation", 1]]}), r"grid.key_leaves\[1\] must be a string or a list"),
        (_spec(seeds="3"), 'seeds must be a count >= 1 or a list of non-negative integers, got "3"'),
        (_spec(seeds=0), "seeds must be a count >= 1 .*got 0"),
        (_spec(seeds=[0, 1.5]), r"seeds must be .*got \[0, 1.5\]"),
        (_spec(name=7), "name must be a string, got 7"),
        (_spec(out=["a"]), r'out must be a string, got \["a"\]'),
        (_spec(datasets=medium), 'datasets must be a non-empty list .*got "seabo-bench'),
        (_spec(threads_per_run="2"), "threads_per_run must be an integer >= 1"),
    ]
    for spec, msg in cases:
        with pytest.raises(sweep.SweepError, match=msg):
            sweep.sweep(spec, out=out, progress=False)
    assert not out.exists() and not ray.is_initialized()

    # what a sweep file accepts: ints for floats, a string or a list for key_leaves, lists for expert_ids
    ok = _spec(
        train={**_spec()["train"], "beta": 1, "lr": 3e-4, "key_leaves": ["observation"], "tensorboard": False},
        methods={
            "iql-seabo": {"expert": "seabo-bench/hopper/expert-v0", "expert_ids": [0, 1], "set": {"iql.tau": 0.01}}
        },
    )
    assert len(sweep.expand(ok)) == 4

    # the command says it as an error, not a traceback
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.replace(f"steps = {STEPS}", 'steps = "many"'))
    from seabo.cli import main

    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    assert 'error: train.steps must be a non-negative integer, got "many"' in capsys.readouterr().err
    assert not out.exists()


def test_option_types_come_from_the_schema():
    """The type of each run option is the Rust schema's (seabo.option_schema()); a choice is
    checked against its words before anything runs."""
    import seabo

    fields = sweep.train_fields()
    expected = {
        "steps": "int",
        "eval_every": "int",
        "checkpoint_every": "int",
        "lockstep": "int",
        "batch_size": "int",
        "hidden_size": "int",
        "k": "int",
        "discount": "float",
        "lr": "float",
        "beta": "float",
        "alpha": "float",
        "eval_obs_noise": "float",
        "temperature": "float",
        "normalize_states": "switch",
        "tensorboard": "switch",
        "no_action_dim": "switch",
        "mode": ("sas", "sa", "ss"),
        "wandb": "str",
        "key_leaves": "str_or_list",
        "expert_ids": "int_list",
        "set": "table",
    }
    assert {k: fields[k] for k in expected} == expected
    assert "any" not in fields.values(), {k: v for k, v in fields.items() if v == "any"}
    schema = {o["name"]: o for o in seabo.option_schema()}
    assert fields["algo"] == tuple(schema["algo"]["choices"]) and "iql" in fields["algo"]
    assert set(schema) <= set(fields)
    assert schema["expectile"]["owners"] == ["iql"] and schema["beta"]["labelling"]
    with pytest.raises(sweep.SweepError, match='train.mode must be one of sas, sa, ss, got "sxs"'):
        sweep.expand(_spec(train={"steps": STEPS, "mode": "sxs"}))


def _descendants(pid: int) -> list[int]:
    """Every living descendant of `pid` (read from /proc)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        kids = children.get(todo.pop(), [])
        out += kids
        todo += kids
    return out


def test_a_local_ray_start_that_times_out_is_tried_again():
    """Ray gives a local node 30 s to register; on a loaded machine the sweep tries again."""
    calls = []

    class FakeRay:
        def __init__(self, failures):
            self.failures = failures

        def init(self, address=None, **kw):
            calls.append(address)
            if calls.count(address) <= self.failures:
                raise Exception("The current node timed out during startup. This could happen ...")

        def shutdown(self):
            calls.append("shutdown")

    sweep._init_ray(FakeRay(2), None, {})
    assert calls == ["local", "shutdown", "local", "shutdown", "local"]
    calls.clear()
    with pytest.raises(RuntimeError, match="did not start in 3 tries.*ray start --head"):
        sweep._init_ray(FakeRay(5), None, {})
    calls.clear()
    with pytest.raises(Exception, match="timed out during startup"):  # a cluster of the user's: no retry
        sweep._init_ray(FakeRay(1), "auto", {})
    assert calls == ["auto"]


def test_ctrl_c_that_ray_turns_into_its_own_error_still_exits_130(monkeypatch, tmp_path):
    """A SIGINT landing inside Ray (e.g. while it starts its cluster) may come back as another
    exception; `seabo sweep` still exits 130, and an error without a Ctrl-C still propagates."""
    sw = sweep  # the module (the package's `seabo.sweep` attribute is the function)

    def interrupted_inside_ray(*a, **k):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs here
        except KeyboardInterrupt:
            raise RuntimeError("ray: failed to start the node") from None
        raise AssertionError("no KeyboardInterrupt")

    before = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(sw, "sweep", interrupted_inside_ray)
    assert sw.main([str(tmp_path / "x.toml")]) == 130
    assert signal.getsignal(signal.SIGINT) is before  # restored

    def broken(*a, **k):
        raise RuntimeError("a real bug")

    monkeypatch.setattr(sw, "sweep", broken)
    with pytest.raises(RuntimeError, match="a real bug"):
        sw.main([str(tmp_path / "x.toml")])


def test_without_address_a_sweep_starts_a_cluster_of_its_own(env, tmp_path, monkeypatch):
    """`ray.init()` with no address joins the cluster RAY_ADDRESS names or the last one `ray
    start` started; a sweep without --address asks Ray for a new local one, and passes
    --address through as given."""
    seen = []

    def init(address=None, **kw):
        seen.append(address)
        raise ConnectionError("stop here")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", init)
    spec_file = tmp_path / "tiny.toml"
    spec_file.write_text(SPEC)
    for address in [None, "10.0.0.5:6379"]:
        with pytest.raises(ConnectionError, match="stop here"):
            sweep.sweep(spec_file, out=tmp_path / f"sw{len(seen)}", address=address, progress=False)
    assert seen == ["local", "10.0.0.5:6379"]


def test_the_progress_bar_of_a_resumed_sweep_starts_at_the_logged_steps(tmp_path):
    """The bar's total is every unfinished run's steps and it starts at what they have logged,
    so the ETA is of the steps left (it once started at 0 and overstated them)."""
    pytest.importorskip("tqdm")
    points = [{"name": f"runs/d/iql/seed{i}", "flags": {"steps": 1000}} for i in range(3)]
    (tmp_path / points[0]["name"]).mkdir(parents=True)
    (tmp_path / points[0]["name"] / "metrics.jsonl").write_text(
        '{"kind":"train","step":500}\n{"kind":"train","step":600}\n'
    )
    bar = sweep._Progress(points, points[:2], tmp_path)  # seed2 is finished
    try:
        assert (bar.bar.total, bar.bar.n) == (2000, 600)
        bar._advance(points[0]["name"], 700)
        bar._advance(points[1]["name"], 100)
        assert bar.bar.n == 800
    finally:
        bar.close()
