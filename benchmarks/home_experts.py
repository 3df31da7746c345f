"""Expert success of the Miniworld home benchmarks on a split (the numbers in docs/home.md).

Usage::

    python benchmarks/home_experts.py --benchmarks home_pick home_place home_nav --episodes 5 --split test

Runs an expert (``--expert planner``: ``gea_envs.make_expert``'s shortest-path planner; ``visual``:
``VisualServoExpert``) for ``--episodes`` seeds ``0..n-1`` of every task and prints success per task
and per benchmark, with the failures' reasons, and how it acts while the target is out of view:
the steps whose frame does not show the target, and how their turns split left / right (a split
there is a label a policy that sees only the frame cannot predict).
"""

from __future__ import annotations

import argparse
import collections
import time

import gymnasium as gym

import gea_envs
from gea_envs.domains.home.expert import VisualServoExpert, visible_target


def sweep(benchmark: str, episodes: int, split: str, tasks: list[str] | None = None, expert: str = "planner") -> dict:
    wins = total = steps = 0
    per_task: dict[str, str] = {}
    failures: collections.Counter[str] = collections.Counter()
    unseen: collections.Counter[str] = collections.Counter()  # out-of-view steps by turn direction
    t0 = time.perf_counter()
    for task in tasks or gea_envs.list_tasks(benchmark):
        env = gym.make(gea_envs.env_id(benchmark, task), split=split)
        policy = gea_envs.make_expert(env) if expert == "planner" else VisualServoExpert(env)
        task_wins = 0
        try:
            for seed in range(episodes):
                obs, info = env.reset(seed=seed)
                done = False
                while not done:
                    action = policy.act(obs)
                    if visible_target(env.unwrapped) is None:
                        unseen["left" if action[1] > 0.1 else "right" if action[1] < -0.1 else "straight"] += 1
                    obs, _, terminated, truncated, info = env.step(action)
                    steps += 1
                    done = terminated or truncated
                task_wins += bool(info["success"])
                if not info["success"]:
                    failures[str(info.get("failure") or "time limit")] += 1
        finally:
            env.close()
        wins, total = wins + task_wins, total + episodes
        per_task[task] = f"{task_wins}/{episodes}"
    return {"benchmark": benchmark, "success": 100.0 * wins / total, "episodes": total, "per_task": per_task,
            "failures": dict(failures), "unseen": dict(unseen), "steps": steps, "seconds": time.perf_counter() - t0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--benchmarks", nargs="+", default=["home_pick", "home_place", "home_nav"])
    parser.add_argument("--tasks", nargs="+", help="default: every task of each benchmark")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--split", default="test")
    parser.add_argument("--expert", choices=["planner", "visual"], default="planner",
                        help="planner: gea_envs.make_expert's shortest-path planner; visual: VisualServoExpert")
    args = parser.parse_args()
    for benchmark in args.benchmarks:
        r = sweep(benchmark, args.episodes, args.split, args.tasks, args.expert)
        print(f"{r['benchmark']}: {r['success']:.1f}% of {r['episodes']} {args.split} episodes "
              f"({r['steps']} steps, {r['seconds']:.0f} s); failures {r['failures']}; target out of view on "
              f"{sum(r['unseen'].values())} steps, turns {r['unseen']}; per task {r['per_task']}",
              flush=True)


if __name__ == "__main__":
    main()
