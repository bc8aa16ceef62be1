"""Benchmark of the PACP optimiser: optimality against exhaustive search, and the time of Algorithm 2.

    nice -n 10 .venv/bin/python scripts/bench_optimizer.py [--instances 120] [--reps 5]

1. Optimality, on ``--instances`` small random instances (N = 3..6, K = 2..4, the
   ``small`` scenario as base so that budgets bind):
   * P2 alone: the lazy greedy (Algorithm 1) against the best link set by
     enumeration, on the P2 instance of Algorithm 2's first iteration (rates
     from P_{1-2} on S^(0)) with Algorithm 2's final priorities;
   * Algorithm 2 as a whole against the best link set with P1 solved exactly
     for each set (priorities fixed at Algorithm 2's final ones).
2. Time of the whole Algorithm 2 (from the initial priorities to the verified
   allocation; building the world, perception and rasters is reported apart),
   on the paper's scenario scaled to N vehicles on a road of 20·N m (the
   paper's density), at N = 10 K = 4, N = 100 K = 32, N = 500 K = 128, plus
   N = 50 and 200 for the growth; each repetition is a fresh instance
   (fresh seed, empty caches).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from pacp_optimizer.algorithm import initial_links, p2_rates, pacp
from pacp_optimizer.optimality import best_joint, best_p2, small_instance
from pacp_optimizer.p1 import solve_knapsack
from pacp_optimizer.p2 import greedy
from pacp_optimizer.problem import build_problem
from pacp_optimizer.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "configs" / "scenarios"


def optimality(n_instances: int) -> None:
    base = load_scenario(SCENARIOS / "small.yaml")
    p2_ratio, joint_ratio, sizes, skipped, k = [], [], [], 0, 0
    t0 = time.perf_counter()
    while min(len(p2_ratio), len(joint_ratio)) < n_instances:
        pb = small_instance(base, k)
        k += 1
        a = pacp(pb)
        allowed = pb.feasible & (a.P >= pb.scn.solver.priority_gate)
        s0 = initial_links(pb)
        u, d = p2_rates(pb, s0, solve_knapsack(pb, s0, a.P))
        s = greedy(pb, a.P, u, d, allowed)
        w1, w2 = pb.scn.utility.omega1_per_Mbit_per_s, pb.scn.utility.omega2_per_m2
        g = w1 * float(np.sum(a.P[s] * d[s])) + w2 * sum(pb.coverage.union_area(j, pb.tx[s & (pb.rx == j)]) for j in range(pb.n))
        opt, _ = best_p2(pb, a.P, u, d, allowed)
        jopt, _ = best_joint(pb, a.P, allowed)
        if opt <= 0 or jopt <= 0:
            skipped += 1  # no admissible link at all: nothing to compare
            continue
        p2_ratio.append(g / opt)
        joint_ratio.append(a.utility / jopt)
        sizes.append((pb.n, pb.K, int(allowed.sum())))
    bound = 1 - 1 / math.e
    print(f"optimality on {len(sizes)} instances (N = 3..6, K = 2..4, {min(s[2] for s in sizes)}-{max(s[2] for s in sizes)} "
          f"admissible links each; {skipped} instances without any admissible link skipped), {time.perf_counter() - t0:.1f} s")
    for name, r in (("P2 greedy / P2 optimum", p2_ratio), ("Algorithm 2 / joint optimum (P1 exact per link set)", joint_ratio)):
        r = np.array(r)
        print(f"  {name}: mean {r.mean():.4f}, worst {r.min():.4f}, optimal on {np.mean(r > 1 - 1e-9) * 100:.0f}% "
              f"of {r.size} instances, below (1 - 1/e) = {bound:.4f} on {int(np.sum(r < bound - 1e-12))}")


def timing(reps: int) -> None:
    base = load_scenario(SCENARIOS / "paper_default.yaml")
    print(f"Algorithm 2, median of {reps} fresh instances (knapsack P1-2; building the instance not included)")
    rows = []
    for n, k in ((10, 4), (50, 16), (100, 32), (200, 64), (500, 128)):
        scn = base.replace(
            traffic__vehicles=n, traffic__parked_cars=max(1, 3 * n // 10), traffic__pedestrians=max(1, 4 * n // 10),
            road__length_m=20.0 * n, channel__subchannels=k,
        )
        times, builds, iters, links = [], [], [], 0
        for rep in range(reps if n <= 200 else max(2, reps // 2)):
            t0 = time.perf_counter()
            pb = build_problem(scn, seed=base.seed + rep)
            builds.append(time.perf_counter() - t0)
            a = pacp(pb)
            times.append(a.time_s)
            iters.append(a.iterations)
            links = pb.m
        med = statistics.median(times)
        rows.append((n, med))
        print(f"  N = {n:3d}, K = {k:3d}: {links:5d} candidate links, {med * 1e3:8.1f} ms "
              f"(min {min(times) * 1e3:.1f}, max {max(times) * 1e3:.1f}), iterations {statistics.median(iters):g}, "
              f"instance build {statistics.median(builds):.2f} s")
    (n0, t0), (n1, t1) = rows[0], rows[-1]
    print(f"  growth: time ∝ N^{math.log(t1 / t0) / math.log(n1 / n0):.2f} from N = {n0} to {n1}")
    pb = build_problem(base.replace(traffic__vehicles=100, traffic__parked_cars=30, traffic__pedestrians=40,
                                    road__length_m=2000.0, channel__subchannels=32), seed=base.seed)
    pacp(pb)  # warm the priority caches, so that the comparison is of the P1-2 solvers
    t_knap = pacp(pb).time_s
    t_lp = pacp(pb, "lp").time_s
    print(f"  N = 100, K = 32, warm caches: Algorithm 2 with the knapsack {t_knap * 1e3:.1f} ms, with the cvxpy LP {t_lp * 1e3:.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=120, help="small instances with some admissible link (default 120)")
    ap.add_argument("--reps", type=int, default=5, help="fresh instances per timing point (default 5)")
    args = ap.parse_args()
    optimality(args.instances)
    timing(args.reps)


if __name__ == "__main__":
    from pacp_cli.main import run_guarded

    sys.exit(run_guarded(Path(__file__).name, main))
