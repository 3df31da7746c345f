"""Leaderboard throughput: episodes/s of the same run with 1 and 2 local workers, side by side.

    python benchmarks/leaderboard_throughput.py --benchmark babyai --episodes 10

Times whole `gea-leaderboard run` invocations (worker start-up included) into fresh temporary
output directories; the two runs produce the same episodes (see the determinism test).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from leaderboard.cli import main as leaderboard


def timed_run(args: argparse.Namespace, workers: int, out: Path) -> float:
    start = time.perf_counter()
    code = leaderboard(["run", "--agent", args.agent, "--benchmarks", args.benchmark, "--tasks", args.tasks,
                        "--episodes", str(args.episodes), "--workers", str(workers), "--video-episodes", "0",
                        "--no-progress", "--out", str(out)])
    if code != 0:
        raise SystemExit(f"leaderboard run failed with exit code {code}")
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--agent", default="expert")
    parser.add_argument("--benchmark", default="babyai")
    parser.add_argument("--tasks", default="GoToRedBall,GoToLocalS8N7,OpenDoorColor,PickupLoc")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per task")
    args = parser.parse_args()
    n_episodes = args.episodes * len(args.tasks.split(","))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            seconds = timed_run(args, workers, Path(tmp) / f"w{workers}")
            rows.append((workers, seconds, n_episodes / seconds))
    print(f"\n{args.agent} on {args.benchmark} ({args.tasks}), {n_episodes} episodes per run\n")
    print("| workers | wall time (s) | episodes/s |\n|---|---|---|")
    for workers, seconds, rate in rows:
        print(f"| {workers} | {seconds:.1f} | {rate:.2f} |")
    print(f"\nspeed-up 2 vs 1 workers: {rows[1][2] / rows[0][2]:.2f}x")


if __name__ == "__main__":
    main()
