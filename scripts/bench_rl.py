"""RL decision time: p50/p99 of QLearningAgent.decide in µs, learning (ε-greedy + Bellman update) and greedy.

Usage: python scripts/bench_rl.py [--n 100000] [--seed 0]
Also times the dynamic-weighted strategy's blend for one cycle.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from deepnncar.decision import ControllerOutputs, CvOutput
from deepnncar.rl.agent import QLearningAgent, QLearningParams
from deepnncar.rl.qtable import QTable
from deepnncar.rl.strategy import DynamicWeightedStrategy


def inputs(n: int, seed: int) -> tuple[list[float], list[float], list[int]]:
    rng = np.random.default_rng(seed)
    theta_lec = [float(x) for x in rng.uniform(10.0, 20.0, n)]
    theta_cv = [float(x) for x in rng.choice([10.0, 15.0, 20.0], n)]
    lanes = [int(x) for x in rng.choice([0, 1, 2], n, p=[0.05, 0.25, 0.7])]
    return theta_lec, theta_cv, lanes


def time_agent(agent: QLearningAgent, n: int, seed: int) -> np.ndarray:
    theta_lec, theta_cv, lanes = inputs(n, seed)
    out = np.empty(n, dtype=np.int64)
    clock = time.perf_counter_ns
    decide = agent.decide
    for i in range(n):
        t0 = clock()
        decide(theta_lec[i], theta_cv[i], lanes[i])
        out[i] = clock() - t0
    return out / 1000.0


def report(name: str, us: np.ndarray) -> None:
    p50, p99, mx = np.percentile(us, 50), np.percentile(us, 99), us.max()
    print(f"{name:<28} n={us.size:>7}  p50 {p50:6.2f} µs  p99 {p99:6.2f} µs  max {mx:8.1f} µs")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    table = QTable.zeros()
    learner = QLearningAgent(QLearningParams(), table, np.random.default_rng(args.seed), learning=True)
    report("decide, learning", time_agent(learner, args.n, args.seed))
    greedy = QLearningAgent(QLearningParams(), table, np.random.default_rng(args.seed), learning=False)
    greedy.decide(15.0, 15.0, 2)  # builds the greedy cache once (counted separately below)
    report("decide, greedy (hold)", time_agent(greedy, args.n, args.seed + 1))
    t0 = time.perf_counter()
    nearest = QLearningAgent(
        QLearningParams(unvisited_rule="nearest"), table, np.random.default_rng(args.seed), learning=False
    )
    nearest.decide(15.0, 15.0, 2)
    print(f"{'greedy cache build (nearest)':<28} {1000 * (time.perf_counter() - t0):.1f} ms, once per table load")
    report("decide, greedy (nearest)", time_agent(nearest, args.n, args.seed + 2))

    strategy = DynamicWeightedStrategy(15.60)
    outputs = ControllerOutputs(label=1, speed_mps=0.3, cv=CvOutput(20.0, 2, "right", False), theta_lec=16.0, rl=None)
    clock = time.perf_counter_ns
    us = np.empty(args.n)
    for i in range(args.n):
        t0 = clock()
        strategy.decide(outputs)
        us[i] = (clock() - t0) / 1000.0
    report("DW strategy blend", us)
    print(f"table coverage after the learning run: {np.count_nonzero(table.visits) / table.visits.size:.3%}")


if __name__ == "__main__":
    main()
