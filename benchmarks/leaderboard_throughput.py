"""Leaderboard throughput: steps/s of a raw simulator loop vs whole ``gea-leaderboard run``
commands, side by side in one run (the table of issue #18).

    python benchmarks/leaderboard_throughput.py                        # BabyAI GoToRedBall, random
    python benchmarks/leaderboard_throughput.py --episodes 100,600 --workers 1,2
    python benchmarks/leaderboard_throughput.py --agent expert --benchmark metaworld \\
        --tasks reach,drawer-open,button-press,door-open --episodes 5

*raw*: the same gea env stepped in a plain Python loop in this process (env built, imports done:
the simulator's own step + render and the agent, nothing else), over the episodes the leaderboard
runs (same seeds, so the same steps; checked). *harness*: ``python -m leaderboard run`` as a user
runs it, timed from the process start to its exit: interpreter start, imports, worker start-up,
episodes, durable writes and the report (tables, CIs, plot, HTML). The ratio is harness steps/s
over raw steps/s; its targets are >= 0.9 with 1 worker and >= 0.8 N with N workers. Each episode
count's raw loop is timed before and after its harness runs and averaged, so that load that
comes and goes on a shared machine weighs on both sides alike; the load average is printed, and
each side's CPU seconds (the raw loop's process; the command with all its workers) beside its
wall time: on a machine saturated by other jobs the wall-time ratio tends to the CPU ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym  # noqa: E402

from gea_api.agents import make_agent  # noqa: E402
from gea_envs import load_benchmarks, register_benchmarks, spec_of  # noqa: E402
from leaderboard.runner import EpisodeItem, plan_episodes  # noqa: E402

TARGET_1_WORKER = 0.9
TARGET_PER_WORKER = 0.8


def raw_loop(agent_spec: str, items: list[EpisodeItem]) -> int:
    """Steps of ``items`` run by the agent in a plain loop: one env per task, as a worker keeps."""
    agent, steps, envs = make_agent(agent_spec), 0, {}
    for item in items:
        env = envs.get(item.env_id) or envs.setdefault(item.env_id, gym.make(item.env_id, split=item.split))
        obs, _ = env.reset(seed=item.seed)
        agent.reset(0, spec_of(env), env, item.seed)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(agent.act([obs], [0])[0])
            steps, done = steps + 1, terminated or truncated
    for env in envs.values():
        env.close()
    return steps


def timed_raw(args: argparse.Namespace, episodes: int) -> tuple[int, float, float]:
    """(steps, wall s, CPU s) of the raw loop."""
    items = plan_episodes(load_benchmarks(), {args.benchmark: args.tasks.split(",")}, args.split,
                          {args.benchmark: episodes}, args.seed)
    start, cpu = time.perf_counter(), time.process_time()
    steps = raw_loop(args.agent, items)
    return steps, time.perf_counter() - start, time.process_time() - cpu


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)  # waited-for processes and their children
    return usage.ru_utime + usage.ru_stime


def timed_harness(args: argparse.Namespace, episodes: int, workers: int, out: Path) -> tuple[int, float, float]:
    """(steps, wall s, CPU s of the command and its workers) of one ``gea-leaderboard run``."""
    command = [sys.executable, "-m", "leaderboard", "run", "--agent", args.agent, "--benchmarks", args.benchmark,
               "--tasks", args.tasks, "--split", args.split, "--seed", str(args.seed), "--episodes", str(episodes),
               "--workers", str(workers), "--video-episodes", "0", "--out", str(out)]
    start, cpu = time.perf_counter(), children_cpu()
    # Progress bar on (stderr, discarded), as a user runs it.
    done = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seconds, cpu = time.perf_counter() - start, children_cpu() - cpu
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    if any(r["status"] != "ok" for r in records):
        raise SystemExit(f"{out}: episodes recorded as errors; the timing would not be comparable")
    return sum(r["length"] for r in records), seconds, cpu


@dataclass(frozen=True)
class Timing:
    steps: int
    seconds: float  # wall clock
    cpu: float  # user + system, all processes of the side

    @property
    def rate(self) -> float:
        return self.steps / self.seconds


def log(text: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}, load {os.getloadavg()[0]:.1f}] {text}", file=sys.stderr, flush=True)


def target(workers: int) -> float:
    return TARGET_1_WORKER if workers == 1 else TARGET_PER_WORKER * workers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--agent", default="random")
    parser.add_argument("--benchmark", default="babyai")
    parser.add_argument("--tasks", default="GoToRedBall", help="comma-separated tasks of the benchmark")
    parser.add_argument("--split", default="test")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", default="100,600", help="comma-separated episode counts (per task)")
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    args = parser.parse_args()
    register_benchmarks(load_benchmarks())
    counts = [int(e) for e in args.episodes.split(",")]
    worker_counts = [int(w) for w in args.workers.split(",")]
    load_before = os.getloadavg()
    timed_raw(args, 2)  # warm-up: imports, minigrid's tile cache
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for episodes in counts:
            raw_steps, first, first_cpu = timed_raw(args, episodes)
            log(f"{episodes} episodes: raw loop {first:.1f} s")
            harness = {}
            for workers in worker_counts:
                harness[workers] = timed_harness(args, episodes, workers, Path(tmp) / f"e{episodes}-w{workers}")
                log(f"{episodes} episodes: gea-leaderboard run, {workers} workers, {harness[workers][1]:.1f} s")
            raw_steps_again, second, second_cpu = timed_raw(args, episodes)
            log(f"{episodes} episodes: raw loop again {second:.1f} s")
            assert raw_steps == raw_steps_again
            raw = Timing(raw_steps, (first + second) / 2, (first_cpu + second_cpu) / 2)
            for workers, (steps, seconds, cpu) in harness.items():
                if steps != raw_steps:
                    raise SystemExit(f"harness ran {steps} steps, the raw loop {raw_steps}: not the same episodes")
                rows.append((episodes, workers, raw, Timing(steps, seconds, cpu)))
    load_after = os.getloadavg()
    print(f"\n{args.agent} on {args.benchmark}/{args.tasks}, {args.split} split, seed {args.seed}, no video; "
          f"{os.cpu_count()} CPUs, load average (1 min) {load_before[0]:.1f} before, {load_after[0]:.1f} after\n")
    print("| episodes | steps | workers | raw loop s (CPU s) | raw loop steps/s | `gea-leaderboard run` s (CPU s) "
          "| `gea-leaderboard run` steps/s | ratio | target |")
    print("|---|---|---|---|---|---|---|---|---|")
    for episodes, workers, raw, harness in rows:
        ratio = harness.rate / raw.rate
        mark = "met" if ratio >= target(workers) else "not met"
        print(f"| {episodes} | {raw.steps:,} | {workers} | {raw.seconds:.1f} ({raw.cpu:.1f}) | {raw.rate:,.0f} "
              f"| {harness.seconds:.1f} ({harness.cpu:.1f}) | {harness.rate:,.0f} | {ratio:.2f} "
              f"| >= {target(workers):.1f}: {mark} |")


if __name__ == "__main__":
    main()
