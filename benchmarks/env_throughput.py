"""Steps per second of the raw simulators vs the gea envs that wrap them, with the same rendering.

Both sides take random actions for a fixed number of steps, render an RGB frame of the same size
every step, and reset at episode end (resets are inside the timed loop). Each side first takes
50 untimed steps (lazy imports, GL warm-up, minigrid's shared tile cache), then the timed steps
run in alternating chunks (raw, gea, raw, gea, ...) so that a change in machine load during
the run hits both sides alike:

* BabyAI raw: the minigrid level (``gym.make("BabyAI-<task>-v0").unwrapped``), ``get_frame`` at
  the tile size the gea env uses, resized to ``--render-size`` (what the gea env does per step).
* Meta-World raw: the metaworld v3 sim built by ``make_metaworld_sim`` (corner3 camera at
  ``--render-size``, the same render-quality settings as the gea env), ``sim.render()`` per step.
* wrapped: ``gym.make("gea/...", split="train")``, the same random actions as text / vectors and
  the same episode seeds, so both sides run identical episodes.

The ratio wrapped/raw is the share of raw throughput the common interface keeps (1.0 = no cost).

Usage:
    MUJOCO_GL=egl python benchmarks/env_throughput.py --steps 500 [--babyai-steps 3000] [--render-size 128]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import platform
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import gea_envs  # noqa: E402,F401  (registers gea/*)
from gea_envs.core import TextActionSpace, as_render_size, resize_rgb  # noqa: E402

BABYAI_TASKS = ("GoToRedBall", "Pickup")  # an 8x8 room and a 22x22 3x3-room maze
METAWORLD_TASKS = ("drawer-open", "reach")
WARMUP = 50


class Runner:
    """One side of a comparison: ``step()`` takes a random action (resetting at episode end)."""

    def __init__(self, step: Callable[[], None], close: Callable[[], None], enter: Callable[[], None] = lambda: None):
        self.step, self.close, self.enter = step, close, enter
        self.seconds = 0.0
        self.steps = 0

    def run(self, steps: int, timed: bool = True) -> None:
        self.enter()
        start = time.perf_counter()
        for _ in range(steps):
            self.step()
        if timed:
            self.seconds += time.perf_counter() - start
            self.steps += steps

    @property
    def rate(self) -> float:
        return self.steps / self.seconds


def compare(raw: Runner, ours: Runner, steps: int, chunks: int) -> tuple[float, float]:
    """Steps/s of both runners over ``steps`` timed steps each, interleaved in ``chunks``."""
    try:
        for runner in (raw, ours):
            runner.run(WARMUP, timed=False)
        sizes = [steps // chunks + (i < steps % chunks) for i in range(chunks)]
        for size in sizes:
            raw.run(size)
            ours.run(size)
        return raw.rate, ours.rate
    finally:
        raw.close()
        ours.close()


def raw_babyai(task: str, size: tuple[int, int], seed: int) -> Runner:
    import minigrid  # noqa: F401  (registers BabyAI-*)

    level = gym.make(f"BabyAI-{task}-v0").unwrapped
    rng = np.random.default_rng(seed)
    tile = max(1, math.ceil(max(size[0] / level.height, size[1] / level.width)))
    episode = [seed]

    def reset() -> None:
        with contextlib.redirect_stdout(io.StringIO()):  # "Sampling rejected" chatter
            level.reset(seed=episode[0])
        episode[0] += 1
        resize_rgb(level.get_frame(highlight=False, tile_size=tile), size)

    def step() -> None:
        _, _, terminated, truncated, _ = level.step(int(rng.integers(7)))
        resize_rgb(level.get_frame(highlight=False, tile_size=tile), size)
        if terminated or truncated:
            reset()

    reset()
    return Runner(step, level.close)


def raw_metaworld(task: str, size: tuple[int, int], seed: int) -> Runner:
    from gea_envs.domains.metaworld import close_metaworld_sim, make_metaworld_sim

    sim = make_metaworld_sim(task, *size)
    rng = np.random.default_rng(seed)
    episode = [seed]

    def reset() -> None:
        sim.seed(episode[0])
        episode[0] += 1
        sim.reset()
        sim.render()

    def step() -> None:
        _, _, _, truncated, info = sim.step(rng.uniform(-1.0, 1.0, size=4).astype(np.float32))
        sim.render()
        if truncated or info["success"]:
            reset()

    def enter() -> None:
        # The gea env in this process has its own GL context; make the raw sim's current (once
        # per chunk; a lone raw sim never needs to).
        sim.mujoco_renderer._viewers["rgb_array"].make_context_current()

    reset()
    return Runner(step, lambda: close_metaworld_sim(sim), enter)


def gea_env(env_id: str, size: tuple[int, int] | None, seed: int) -> Runner:
    """The gea env under random actions; ``size=None`` keeps the benchmark's render size."""
    env = gym.make(env_id, split="train", **({} if size is None else {"render_size": size}))
    space = env.action_space
    rng = np.random.default_rng(seed)
    episode = [seed]

    # Same action draws and episode seeds as the raw loops (train split: sim seed = reset seed),
    # so both sides run the very same episodes and only the interface differs.
    def action() -> Any:
        if isinstance(space, TextActionSpace):
            return space.actions[int(rng.integers(space.n))]
        return rng.uniform(-1.0, 1.0, size=space.shape).astype(np.float32)

    def reset() -> None:
        env.reset(seed=episode[0])
        episode[0] += 1

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(action())
        if terminated or truncated:
            reset()

    reset()
    return Runner(step, env.close)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=500, help="timed steps per Meta-World env and side (default 500)")
    parser.add_argument(
        "--babyai-steps", type=int, default=None, help="timed steps per BabyAI env and side (default 6 x --steps)"
    )
    parser.add_argument("--render-size", type=int, nargs="+", default=[128], help="H or H W (default 128)")
    parser.add_argument("--chunks", type=int, default=5, help="alternating raw/gea chunks per env (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    babyai_steps = args.babyai_steps or 6 * args.steps
    size = as_render_size(args.render_size[0] if len(args.render_size) == 1 else args.render_size)

    rows = []
    for task in BABYAI_TASKS:
        raw = raw_babyai(task, size, args.seed)
        ours = gea_env(f"gea/BabyAI-{task}-v0", size, args.seed)
        rows.append((f"BabyAI {task}", babyai_steps, *compare(raw, ours, babyai_steps, args.chunks)))
    for task in METAWORLD_TASKS:
        raw = raw_metaworld(task, size, args.seed)
        ours = gea_env(f"gea/MetaWorld-{task}-v0", size, args.seed)
        rows.append((f"Meta-World {task}", args.steps, *compare(raw, ours, args.steps, args.chunks)))

    print(
        f"Random actions, RGB {size[0]}x{size[1]} rendered every step, same episodes on both sides, "
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}, {platform.machine()}, {os.cpu_count()} CPUs\n"
    )
    print("| env | steps | raw steps/s | gea env steps/s | gea / raw |")
    print("|---|---:|---:|---:|---:|")
    for name, steps, raw_rate, gea_rate in rows:
        print(f"| {name} | {steps} | {raw_rate:,.0f} | {gea_rate:,.0f} | {gea_rate / raw_rate:.2f} |")


if __name__ == "__main__":
    main()
