#!/usr/bin/env python3
"""Learning check: IQL on true rewards, IQL + SEABO rewards (expert = best episode of
`seabo-bench/hopper/expert-v0`) and BC (IQL's actor with temperature 0, i.e. unweighted
regression) on the shared Hopper datasets; normalized score at the end of each run.

    MINARI_DATASETS_PATH=../shared/minari python benchmarks/learning_check.py \
        --seabo target/release/seabo --steps 100000 --seeds 0 1 2

`--smoke` runs a few hundred steps with one evaluation episode (what CI runs). Prints a
Markdown table; every run directory (metrics.jsonl, learning_curve.png) stays under --runs.
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys

METHODS = {
    "IQL (true rewards)": [],
    "IQL + SEABO": ["--expert", "seabo-bench/hopper/expert-v0", "--expert-episodes", "1"],
    "BC": ["--temperature", "0"],  # IQL at temperature 0, as in the README table (seabo sweep uses --algo bc)
}


def run(seabo, dataset, method, seed, a, runs):
    out = (
        runs / f"{dataset.replace('/', '_')}-{method.split()[0].lower()}{'-seabo' if 'SEABO' in method else ''}-s{seed}"
    )
    if (out / "checkpoint.safetensors").exists() and not a.force:
        rec = None
        for line in open(out / "metrics.jsonl"):
            r = json.loads(line)
            if r.get("kind") == "eval":
                rec = r
        if rec is not None and rec["step"] == a.steps:
            return rec
        subprocess.run(["rm", "-rf", str(out)], check=True)
    elif out.exists():
        subprocess.run(["rm", "-rf", str(out)], check=True)
    cmd = [
        seabo,
        "train",
        dataset,
        *METHODS[method],
        "--steps",
        str(a.steps),
        "--seed",
        str(seed),
        "--eval-every",
        str(a.eval_every or a.steps),
        "--eval-episodes",
        str(a.episodes),
        "--checkpoint-every",
        str(a.steps),
        "--log-every",
        str(min(1000, a.steps)),
        "--out",
        str(out),
        "--json",
        "-q",
        *a.train_args.split(),
    ]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])["last_eval"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seabo", default=os.environ.get("SEABO_BIN", "seabo"))
    ap.add_argument("--datasets", nargs="+", default=["seabo-bench/hopper/medium-v0", "seabo-bench/hopper/mixed-v0"])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--eval-every", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--runs", default="runs/learning_check")
    ap.add_argument("--force", action="store_true", help="retrain runs that already finished")
    ap.add_argument("--train-args", default="", help='more `seabo train` flags for every run, e.g. "--hidden-size 128"')
    ap.add_argument("--smoke", action="store_true", help="300 steps, 1 episode, 1 seed, medium-v0 only")
    a = ap.parse_args()
    if a.smoke:
        a.steps, a.episodes, a.seeds, a.datasets = 300, 1, [0], a.datasets[:1]
    runs = pathlib.Path(a.runs)
    runs.mkdir(parents=True, exist_ok=True)
    results = {}
    for ds in a.datasets:
        for m in a.methods:
            scores = []
            for s in a.seeds:
                rec = run(a.seabo, ds, m, s, a, runs)
                scores.append(rec["normalized_mean"])
                print(f"{ds} {m} seed {s}: {rec['normalized_mean']:.1f}", file=sys.stderr, flush=True)
            results[(ds, m)] = scores
    print(
        f"\nHopper-v5, normalized score after {a.steps} gradient steps ({a.episodes} evaluation episodes, "
        f"seeds {a.seeds}; mean ± std over seeds{'; ' + a.train_args if a.train_args else ''})\n"
    )
    print("| dataset | " + " | ".join(a.methods) + " |")
    print("|---|" + "---|" * len(a.methods))
    for ds in a.datasets:
        cells = []
        for m in a.methods:
            sc = results[(ds, m)]
            sd = statistics.pstdev(sc) if len(sc) > 1 else 0.0
            cells.append(f"{statistics.mean(sc):.1f} ± {sd:.1f}")
        print(f"| {ds.split('/')[-1]} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
