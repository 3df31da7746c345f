"""How much of an episode's return-to-go does its step count alone predict, per task?

Reads a ``gea-collect --keep-failures`` directory (every attempt of the collecting agent, successes
and failures, with the env's rewards) and prints, per task, the variance of the discounted
return-to-go ``G_t`` over all steps and the R^2 of ``E[G | t]`` (the mean return-to-go at each step
index: the best any function of the step count alone can do on this data). It is the case for
``gea-rl --critic-state step``: a context-1 policy's critic cannot see how long its episode has run.

    python benchmarks/gea_rl_return_vs_step.py --data runs/data/s16-base-t1-rl-levels
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq


def returns_to_go(rewards: np.ndarray, gamma: float) -> np.ndarray:
    out, running = np.zeros(len(rewards)), 0.0
    for i in range(len(rewards) - 1, -1, -1):
        running = rewards[i] + gamma * running
        out[i] = running
    return out


def task_steps(task_dir: Path, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """(return-to-go, step index) of every acted step of every recorded attempt of one task."""
    returns, steps = [], []
    for shard in sorted(task_dir.glob("*.parquet")):  # attempts-* (successes) and failures-*
        table = pq.read_table(shard, columns=["episode", "step", "reward"]).to_pandas()
        for _, episode in table.groupby("episode"):
            rewards = episode.sort_values("step")["reward"].to_numpy()[:-1]  # the last row is the final frame
            returns.append(returns_to_go(rewards, gamma))
            steps.append(np.arange(len(rewards)))
    return np.concatenate(returns), np.concatenate(steps)


def r2_of_step_mean(returns: np.ndarray, steps: np.ndarray) -> float:
    by_step: dict[int, list[float]] = defaultdict(list)
    for g, t in zip(returns, steps, strict=True):
        by_step[int(t)].append(g)
    means = {t: np.mean(v) for t, v in by_step.items()}
    fitted = np.array([means[int(t)] for t in steps])
    return float(1 - ((returns - fitted) ** 2).mean() / returns.var())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, type=Path, help="a gea-collect --keep-failures directory")
    parser.add_argument("--gamma", type=float, default=0.999, help="gea-rl's default (the paper's)")
    args = parser.parse_args()
    if not (args.data / "manifest.json").is_file():
        raise SystemExit(f"{args.data} is not a gea-collect directory (no manifest.json)")
    for task_dir in sorted(p for p in (args.data / "data").iterdir() if p.is_dir()):
        failures = len(list(task_dir.glob("failures-*.parquet")))
        if not failures:
            print(f"{task_dir.name}: no failures-*.parquet (collected without --keep-failures): skipped")
            continue
        returns, steps = task_steps(task_dir, args.gamma)
        print(f"{task_dir.name}: {len(returns)} steps, return-to-go variance {returns.var():.4f}, "
              f"R^2 of E[G | step] {r2_of_step_mean(returns, steps):.3f}")


if __name__ == "__main__":
    main()
