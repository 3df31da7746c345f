"""Steps per second of MiniWoB++ driven raw vs through the gea env, same browser and actions.

* raw: :class:`gea_envs.domains.miniwob.Browser` (the same headless Chromium flags) stepped with
  miniwob action dicts (``CLICK_COORDS`` at a random patch centre), each step returning miniwob's
  observation (DOM + 160x210 screenshot): what any MiniWoB agent pays.
* wrapped: ``gym.make("gea/MiniWoB-<task>-v0")`` with the same random taps as text actions
  (``tap X Y``): parsing, DOM parsing for the expert, resizing to ``--render-size``.

Both reset at episode end (resets are inside the timed loop) and start from the same seeds; the
timed steps alternate in chunks (raw, wrapped, raw, ...) so machine load hits both alike.

Usage:
    python benchmarks/miniwob_throughput.py --steps 300 [--tasks click-button enter-text] [--render-size 160]
"""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import numpy as np

import gea_envs  # noqa: F401  (registers gea/*)
from gea_envs.domains.miniwob import Browser, UIActionGrammar

WARMUP = 10
CHUNK = 50


class Side:
    def __init__(self, name: str, step, close):
        self.name, self._step, self.close = name, step, close
        self.seconds, self.steps = 0.0, 0

    def run(self, steps: int, timed: bool = True) -> None:
        start = time.perf_counter()
        for _ in range(steps):
            self._step()
        if timed:
            self.seconds += time.perf_counter() - start
            self.steps += steps


def raw_side(task: str, rng: np.random.Generator) -> Side:
    browser = Browser(task)
    grammar = UIActionGrammar()
    state = {"seed": 0}
    browser.reset(state["seed"])

    def step() -> None:
        x, y = rng.integers(grammar.grid[0]), rng.integers(grammar.grid[1])
        coords = np.array(grammar.patch_centre(int(x), int(y), browser.width, browser.height), dtype=np.float32)
        obs, meta = browser.step(browser.action("CLICK_COORDS", coords=coords))
        if meta["done"]:
            state["seed"] += 1
            browser.reset(state["seed"])

    return Side("raw", step, browser.close)


def wrapped_side(task: str, rng: np.random.Generator, render_size: int) -> Side:
    env = gym.make(f"gea/MiniWoB-{task}-v0", split="train", render_size=render_size)
    grammar = UIActionGrammar()
    state = {"seed": 0}
    env.reset(seed=state["seed"])

    def step() -> None:
        x, y = rng.integers(grammar.grid[0]), rng.integers(grammar.grid[1])
        _, _, terminated, truncated, _ = env.step(f"tap {x} {y}")
        if terminated or truncated:
            state["seed"] += 1
            env.reset(seed=state["seed"])

    return Side("wrapped", step, env.close)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--tasks", nargs="+", default=["click-button", "enter-text"])
    parser.add_argument("--render-size", type=int, default=160)
    args = parser.parse_args()
    machine = platform.processor() or platform.machine()
    print(f"# MiniWoB++ throughput, {args.steps} random-tap steps per side, {machine}")
    print("| task | raw steps/s | wrapped steps/s | wrapped/raw |\n|---|---|---|---|")
    for task in args.tasks:
        sides = [raw_side(task, np.random.default_rng(0)), wrapped_side(task, np.random.default_rng(0),
                                                                         args.render_size)]
        try:
            for side in sides:
                side.run(WARMUP, timed=False)
            done = 0
            while done < args.steps:
                chunk = min(CHUNK, args.steps - done)
                for side in sides:
                    side.run(chunk)
                done += chunk
            raw, wrapped = (s.steps / s.seconds for s in sides)
            print(f"| {task} | {raw:.1f} | {wrapped:.1f} | {wrapped / raw:.2f} |", flush=True)
        finally:
            for side in sides:
                side.close()


if __name__ == "__main__":
    main()
