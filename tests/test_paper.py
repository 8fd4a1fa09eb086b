"""The paper's reported scores (python/seabo/paper_scores.toml) and how runs are matched to them."""

import math

import pytest

from seabo import paper


def test_each_table_adds_up_to_the_papers_own_total_row():
    # a mistyped cell shows up as a column whose rows no longer sum to the paper's Total Score
    for name, table in paper.tables()["tables"].items():
        last = table.get("total") or table.get("average")
        assert last, f"{name} keeps the paper's last row"
        for method, expected in last.items():
            cells = [r[method] for r in table["rows"] if method in r]
            assert len(cells) == len(table["rows"]), (name, method)
            means = [c[0] if isinstance(c, list) else c for c in cells]
            got = sum(means) if "total" in table else sum(means) / len(means)
            assert math.isclose(got, expected, abs_tol=0.051 * len(cells) if "total" in table else 0.05), (
                name,
                method,
                got,
                expected,
            )


def test_scores_cite_paper_table_and_row():
    rows = paper.scores()
    hopper = [r for r in rows if r["task"] == "hopper-medium-replay" and r["method"] == "iql-seabo"]
    assert [(r["table"], r["mean"], r["std"], r["dataset"]) for r in hopper] == [
        ("Table 1", 92.7, 2.9, "hopper-medium-replay-v2")
    ]
    assert hopper[0]["citation"].endswith("Table 1, row hopper-medium-replay")
    assert "2402.03807" in hopper[0]["citation"]
    # AntMaze rows carry the family's prefix; means without a std keep None
    assert paper.reported("antmaze-large-play", "iql-seabo")["mean"] == 50.8
    assert paper.reported("hopper-medium", "bc")["std"] is None
    assert paper.reported("hopper-simple", "iql") is None


@pytest.mark.parametrize(
    "dataset, task, version, source",
    [
        ("mujoco/hopper/medium-v0", "hopper-medium", "v0", "Minari mujoco/hopper/medium-v0"),
        ("D4RL/antmaze/umaze-diverse-v1", "antmaze-umaze-diverse", "v1", "Minari D4RL/antmaze/umaze-diverse-v1"),
        ("D4RL/pen/human-v2", "pen-human", "v2", "Minari D4RL/pen/human-v2"),
        ("/data/d4rl/hopper-medium-replay-v2.hdf5", "hopper-medium-replay", "v2", "D4RL file"),
        ("/m/d4rl/walker2d/medium-expert-v2/data", "walker2d-medium-expert", "v2", "D4RL walker2d-medium-expert-v2"),
        ("runs/some-folder", None, None, "runs/some-folder"),
    ],
)
def test_dataset_version_names_the_task_and_where_it_came_from(dataset, task, version, source):
    d = paper.dataset_version(dataset)
    assert (d["task"], d["version"]) == (task, version)
    assert d["source"].startswith(source)


def test_only_d4rl_files_of_the_papers_version_are_its_data():
    assert paper.same_data("/x/hopper-medium-v2.hdf5", "v2")
    assert paper.same_data("d4rl/hopper/medium-v2", "v2")
    assert not paper.same_data("mujoco/hopper/medium-v0", "v2")
    assert not paper.same_data("D4RL/antmaze/umaze-v1", "v0")
    assert not paper.same_data("/x/hopper-medium-v1.hdf5", "v2")


@pytest.mark.parametrize(
    "point, key",
    [
        ({"algo": "iql", "rewards": "dataset"}, "iql"),
        ({"algo": "td3bc", "rewards": "seabo", "labeller": "seabo"}, "td3bc-seabo"),
        ({"algo": "iql", "rewards": "seabo", "labeller": "otr", "flags": {"otr_use_actions": True}}, "iql-otr-sa"),
        ({"algo": "iql", "rewards": "seabo", "labeller": "otr", "flags": {}}, "iql-otr"),
        ({"algo": "bc", "rewards": "dataset", "flags": {"top_fraction": 0.1}}, "bc-10"),
        ({"algo": "bc", "rewards": "none"}, "bc"),
        ({"algo": "td3bc", "rewards": "seabo", "labeller": "sqil"}, "td3bc-sqil"),
        (
            {"algo": "iql", "rewards": "seabo", "labeller": "pwil", "flags": {"set": {"pwil.observation_only": True}}},
            "iql-pwil-state",
        ),
        ({"algo": "iql", "rewards": "seabo", "labeller": "pwil", "flags": {"otr_use_actions": True}}, "iql-pwil"),
    ],
)
def test_method_key_names_runs_as_the_paper_file_does(point, key):
    assert paper.method_key(point) == key
