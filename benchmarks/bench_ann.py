"""Benchmark: seabo's approximate ``backend="hnsw"`` next to faiss ``IndexHNSWFlat`` for experts
of a whole dataset, against exact search, in one run on the same machine and queries.

Expert keys (sas, width 25):
- 100k: the first 100,000 transitions of seabo-bench/hopper/expert-v0 (all its episodes);
- 1M:   those 100k replicated 10 times, each copy but the first jittered by Gaussian noise of
        1% of each column's standard deviation (seed 0), so that all keys are distinct and the
        copies sit as close to each other as consecutive expert steps do.
Queries: ``--queries`` transitions of seabo-bench/hopper/medium-v0 drawn uniformly (seed 1).
Exact reference: seabo's exact search (``backend="auto"``, ``"brute"`` from 200k keys; f64 distances).

Both HNSWs use the same parameters: M (links per node and layer; 2M on the bottom layer),
efConstruction, efSearch, and both use every core. For each: build time, query time, recall@1
(share of queries whose reported nearest key is a true nearest key: seabo's distance equals the
exact one, faiss's label has the exact distance) and the largest reward error against exact search
(rewards from each library's own distances: f64 exact distances to the keys seabo's graph found,
faiss's float32 distances).

Usage: python benchmarks/bench_ann.py [--sizes 100000,1000000] [--queries 20000] [--m 16]
       [--ef-construction 100] [--ef-search 64]
"""

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from conftest import read_episodes, transitions  # noqa: E402  (reads ../shared with h5py)

import seabo  # noqa: E402


def expert_keys(size, base):
    if size <= len(base):
        return np.ascontiguousarray(base[:size])
    reps = -(-size // len(base))
    rng = np.random.default_rng(0)
    sd = base.std(axis=0)
    copies = [base] + [base + rng.normal(size=base.shape) * (0.01 * sd) for _ in range(reps - 1)]
    return np.ascontiguousarray(np.concatenate(copies)[:size])


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="100000,1000000", help="expert key counts, comma-separated")
    p.add_argument("--queries", type=int, default=20_000)
    p.add_argument("--m", type=int, default=16)
    p.add_argument("--ef-construction", type=int, default=100)
    p.add_argument("--ef-search", type=int, default=64)
    p.add_argument("--skip-faiss", action="store_true")
    args = p.parse_args()

    base = np.hstack(transitions(read_episodes("seabo-bench/hopper/expert-v0")))
    base = base[:100_000].astype(np.float64)
    qk = np.hstack(transitions(read_episodes("seabo-bench/hopper/medium-v0")))
    rng = np.random.default_rng(1)
    qk = np.ascontiguousarray(qk[rng.choice(len(qk), size=args.queries, replace=False)].astype(np.float64))
    action_dim = 3
    threads = os.cpu_count()
    print(
        f"queries: {len(qk):,} medium-v0 transitions; key width {qk.shape[1]}; {threads} cores; "
        f"M={args.m}, efConstruction={args.ef_construction}, efSearch={args.ef_search}; "
        f"load average {os.getloadavg()[0]:.1f}\n"
    )

    def squash(d):
        return np.exp(-0.5 * d / action_dim)

    cols = ["build (s)", "query (s)", "us/query", "recall@1", "max |dr|"]
    header = f"{'expert keys':>11}  {'contender':<34} " + " ".join(f"{c:>9}" for c in cols)
    lines = []
    for size in [int(s) for s in args.sizes.split(",")]:
        ek = expert_keys(size, base)
        t = time.perf_counter()
        # auto's exact choice for a 1M expert is the KD-tree, slow at width 25: the GEMM brute force
        exact = seabo.Annotator.from_keys(ek, action_dim, backend="auto" if size < 200_000 else "brute")
        t_build = time.perf_counter() - t
        t = time.perf_counter()
        d_exact = exact.distances_from_keys(qk) if hasattr(exact, "distances_from_keys") else None
        r_exact = exact.rewards_from_keys(qk)
        t_query = time.perf_counter() - t
        if d_exact is None:
            d_exact = -np.log(r_exact) * 2.0 * action_dim
        lines.append(
            f"{size:>11,}  {'seabo exact (' + exact.backend + ')':<34} {t_build:9.2f} {t_query:9.2f} "
            f"{1e6 * t_query / len(qk):9.1f} {1.0:9.4f} {0.0:9.1e}"
        )
        print(lines[-1], flush=True)

        t = time.perf_counter()
        ann = seabo.Annotator.from_keys(
            ek,
            action_dim,
            backend="hnsw",
            hnsw_m=args.m,
            hnsw_ef_construction=args.ef_construction,
            hnsw_ef_search=args.ef_search,
        )
        t_build = time.perf_counter() - t
        t = time.perf_counter()
        r = ann.rewards_from_keys(qk)
        t_query = time.perf_counter() - t
        d = -np.log(r) * 2.0 * action_dim
        hit = np.abs(d - d_exact) <= 1e-7 * (1.0 + d_exact)
        lines.append(
            f"{size:>11,}  {'seabo hnsw (hnsw_rs, f32 graph)':<34} {t_build:9.2f} {t_query:9.2f} "
            f"{1e6 * t_query / len(qk):9.1f} {hit.mean():9.4f} {np.max(np.abs(r - r_exact)):9.1e}"
        )
        print(lines[-1], flush=True)
        del ann

        if not args.skip_faiss:
            try:
                import faiss
            except ImportError:
                print("faiss-cpu not installed: pip install faiss-cpu to compare with it")
                args.skip_faiss = True
                continue
            faiss.omp_set_num_threads(threads)
            t = time.perf_counter()
            index = faiss.IndexHNSWFlat(ek.shape[1], args.m)
            index.hnsw.efConstruction = args.ef_construction
            index.add(ek.astype(np.float32))
            t_build = time.perf_counter() - t
            index.hnsw.efSearch = args.ef_search
            t = time.perf_counter()
            d2, labels = index.search(qk.astype(np.float32), 1)
            t_query = time.perf_counter() - t
            rf = squash(np.sqrt(np.maximum(d2[:, 0], 0)))
            d_label = np.sqrt(((ek[labels[:, 0]] - qk) ** 2).sum(axis=1))
            hit = np.abs(d_label - d_exact) <= 1e-7 * (1.0 + d_exact)
            lines.append(
                f"{size:>11,}  {'faiss IndexHNSWFlat (' + faiss.__version__ + ')':<34} {t_build:9.2f} {t_query:9.2f} "
                f"{1e6 * t_query / len(qk):9.1f} {hit.mean():9.4f} {np.max(np.abs(rf - r_exact)):9.1e}"
            )
            print(lines[-1], flush=True)
            del index

    print("\n" + header)
    print("\n".join(lines))
    print(f"\nload average after the run: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
