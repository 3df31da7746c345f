"""Steps per second of the raw simulators vs the gea envs that wrap them: Procgen, Atari, highway-env
and dm-control, with the same rendering on both sides (the companion of ``env_throughput.py``).

Both sides take the same random actions for a fixed number of steps, produce an RGB frame of the
same size every step, and reset at episode end (resets are inside the timed loop, with the same
episode seeds). Each side first takes 50 untimed steps, then the timed steps run in alternating
chunks (raw, gea, raw, gea, ...) so that a change in machine load hits both sides alike:

* Procgen raw: ``shimmy.GymV21CompatibilityV0(procgen.gym_registration.make_env(...))`` built per
  episode with ``start_level=seed, num_levels=1`` (as the gea env does), its 64x64 observation.
* Atari raw: the ALE env (``frameskip=1``, sticky actions 0.25), 4 ``ale.act`` calls per step with
  the last two screens fetched and max-pooled, resized to ``--render-size`` (Dopamine's step).
* highway-env raw: the simulator class, drawn offscreen at ``--render-size`` each step.
* dm-control raw: ``suite.load`` (shadows/MSAA off), ``physics.render(h, w, camera_id=0)`` per step.
* wrapped: ``gym.make("gea/...", split="train")`` (sim seed = reset seed), the same actions as
  text / vectors.

Procgen frames are always its native 64x64 (the gea env's default); the other domains use
``--render-size``. The ratio wrapped/raw is the share of raw throughput the interface keeps.

Usage:
    MUJOCO_GL=egl python benchmarks/env_throughput_more.py [--steps 500] [--render-size 84]
"""

from __future__ import annotations

import argparse
import os
import platform
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from env_throughput import Runner, compare, gea_env  # noqa: E402

import gea_envs  # noqa: E402,F401  (registers gea/*)
from gea_envs.core import as_render_size, resize_rgb  # noqa: E402

PROCGEN_TASKS = ("coinrun", "starpilot")
ATARI_TASKS = ("Pong", "MsPacman")
HIGHWAY_TASKS = ("highway-fast", "parking")
DMC_TASKS = ("cartpole-swingup", "walker-walk")


def raw_procgen(game: str, seed: int) -> Runner:
    from gea_envs.domains.procgen import GymV21CompatibilityV0, make_env

    rng = np.random.default_rng(seed)
    state: dict[str, Any] = {"episode": seed, "sim": None}

    def reset() -> None:
        if state["sim"] is not None:
            state["sim"].close()
        level = state["episode"]
        state["episode"] += 1
        state["sim"] = GymV21CompatibilityV0(
            env=make_env(env_name=game, distribution_mode="easy", start_level=level, num_levels=1, rand_seed=level)
        )
        state["sim"].reset()

    def step() -> None:
        _, _, terminated, truncated, _ = state["sim"].step(int(rng.integers(15)))
        if terminated or truncated:
            reset()

    reset()
    return Runner(step, lambda: state["sim"].close())


def raw_atari(game: str, size: tuple[int, int], seed: int) -> Runner:
    from gea_envs.domains.atari import FRAME_SKIP, make_ale_sim

    sim = make_ale_sim(game)
    ale, actions = sim.ale, list(sim._action_set)
    rng = np.random.default_rng(seed)
    h, w = ale.getScreenDims()
    screens = np.zeros((2, h, w, 3), dtype=np.uint8)
    episode = [seed]

    def reset() -> None:
        sim.reset(seed=episode[0])
        episode[0] += 1
        ale.getScreenRGB(screens[0])
        resize_rgb(screens[0], size)

    def step() -> None:
        action = actions[int(rng.integers(len(actions)))]
        for frame in range(FRAME_SKIP):
            ale.act(action)
            if frame >= FRAME_SKIP - 2:
                ale.getScreenRGB(screens[frame - (FRAME_SKIP - 2)])
            if ale.game_over():
                break
        resize_rgb(np.maximum(screens[0], screens[1]), size)
        if ale.game_over():
            reset()

    reset()
    return Runner(step, sim.close)


def raw_highway(task: str, size: tuple[int, int], seed: int) -> Runner:
    from gea_envs.domains.highway import make_highway_sim, render_highway_sim

    sim = make_highway_sim(task, *size)
    rng = np.random.default_rng(seed)
    episode = [seed]
    discrete = isinstance(sim.action_space, gym.spaces.Discrete)

    def reset() -> None:
        sim.reset(seed=episode[0])
        episode[0] += 1
        render_highway_sim(sim)

    def step() -> None:
        if discrete:
            action: Any = int(rng.integers(sim.action_space.n))
        else:
            action = rng.uniform(-1.0, 1.0, size=sim.action_space.shape).astype(np.float32)
        _, _, terminated, truncated, _ = sim.step(action)
        render_highway_sim(sim)
        if terminated or truncated:
            reset()

    reset()
    return Runner(step, sim.close)


def raw_dmc(task: str, size: tuple[int, int], seed: int) -> Runner:
    from gea_envs.domains.dmc import load_dmc_sim

    sim = load_dmc_sim(task, seed)
    dim = sim.action_spec().shape[0]
    rng = np.random.default_rng(seed)
    episode = [seed]

    def reset() -> None:
        sim.task.random.seed(episode[0])
        episode[0] += 1
        sim.reset()
        sim.physics.render(*size, camera_id=0)

    def step() -> None:
        result = sim.step(rng.uniform(-1.0, 1.0, size=dim))
        sim.physics.render(*size, camera_id=0)
        if result.last():
            reset()

    reset()
    return Runner(step, sim.close)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=500, help="timed steps per highway / dm-control env and side")
    parser.add_argument("--fast-steps", type=int, default=None,
                        help="timed steps per Procgen / Atari env and side (default 6 x --steps)")
    parser.add_argument("--render-size", type=int, nargs="+", default=[84], help="H or H W (default 84)")
    parser.add_argument("--chunks", type=int, default=5, help="alternating raw/gea chunks per env (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    fast_steps = args.fast_steps or 6 * args.steps
    size = as_render_size(args.render_size[0] if len(args.render_size) == 1 else args.render_size)

    rows = []
    for game in PROCGEN_TASKS:
        raw, ours = raw_procgen(game, args.seed), gea_env(f"gea/Procgen-{game}-v0", None, args.seed)
        rows.append((f"Procgen {game} (64x64)", fast_steps, *compare(raw, ours, fast_steps, args.chunks)))
    for game in ATARI_TASKS:
        raw, ours = raw_atari(game, size, args.seed), gea_env(f"gea/Atari-{game}-v0", size, args.seed)
        rows.append((f"Atari {game}", fast_steps, *compare(raw, ours, fast_steps, args.chunks)))
    for task in HIGHWAY_TASKS:
        raw, ours = raw_highway(task, size, args.seed), gea_env(f"gea/Highway-{task}-v0", size, args.seed)
        rows.append((f"highway-env {task}", args.steps, *compare(raw, ours, args.steps, args.chunks)))
    for task in DMC_TASKS:
        raw, ours = raw_dmc(task, size, args.seed), gea_env(f"gea/DMC-{task}-v0", size, args.seed)
        rows.append((f"dm-control {task}", args.steps, *compare(raw, ours, args.steps, args.chunks)))

    print(
        f"Random actions, RGB {size[0]}x{size[1]} (Procgen 64x64) every step, same episodes on both sides, "
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}, {platform.machine()}, {os.cpu_count()} CPUs\n"
    )
    print("| env | steps | raw steps/s | gea env steps/s | gea / raw |")
    print("|---|---:|---:|---:|---:|")
    for name, steps, raw_rate, gea_rate in rows:
        print(f"| {name} | {steps} | {raw_rate:,.0f} | {gea_rate:,.0f} | {gea_rate / raw_rate:.2f} |")


if __name__ == "__main__":
    main()
