"""Steps per second of raw ManiSkill 3 vs the gea env that wraps it, with the same rendering.

The companion of ``env_throughput.py`` (same ``Runner`` / ``compare``: 50 untimed warm-up steps
per side, then alternating raw / gea chunks so that a change in machine load hits both alike).
Both sides take the same random actions, render the ``base_camera`` RGB at ``--render-size`` every
step (CPU simulation, CPU rendering through Vulkan / lavapipe) and reset at episode end with the
same episode seeds:

* raw: ``gym.make("<Task>-v1", obs_mode="rgb", control_mode="pd_joint_pos", sim_backend="cpu",
  render_backend="cpu", max_episode_steps=200)``, the same random draws turned into joint targets
  as the gea env does (4 rad per unit, clipped to the joint limits), and the camera frame taken
  out of its (torch) observation as a numpy array.
* wrapped: ``gym.make("gea/ManiSkill-<Task>-v0", split="train")`` (sim seed = reset seed, 200-step
  limit), the same draws as its [-1, 1] actions.

The ratio wrapped/raw is the share of raw throughput the common interface keeps (1.0 = no cost).

Usage:
    python benchmarks/maniskill_throughput.py [--steps 200] [--render-size 128] [--tasks PushCube StackCube]
"""

from __future__ import annotations

import argparse
import os
import platform

import gymnasium as gym
import numpy as np
from env_throughput import Runner, compare, gea_env

import gea_envs  # noqa: F401  (registers gea/*)
from gea_envs.core import as_render_size

MAX_STEPS = 200  # the gea benchmark's episode limit, given to the raw env too


def raw_maniskill(task: str, size: tuple[int, int], seed: int) -> Runner:
    from gea_envs.domains.maniskill import ARM_RADIANS, CAMERA, CONTROL_MODE, TASKS

    env = gym.make(
        TASKS[task].env_id,
        obs_mode="rgb",
        control_mode=CONTROL_MODE,
        sim_backend="cpu",
        render_backend="cpu",
        sensor_configs={"height": size[0], "width": size[1]},
        max_episode_steps=MAX_STEPS,
    )
    low, high = env.action_space.low, env.action_space.high
    factor = np.full(low.shape, ARM_RADIANS)
    factor[-1] = 1.0  # the gripper
    rng = np.random.default_rng(seed)
    episode = [seed]

    def frame(obs: dict) -> np.ndarray:
        return obs["sensor_data"][CAMERA]["rgb"][0].cpu().numpy()

    def reset() -> None:
        frame(env.reset(seed=episode[0])[0])
        episode[0] += 1

    def step() -> None:
        # The same uniform [-1, 1] draw as the gea side, as joint targets (4 rad per unit, clipped).
        action = np.clip(rng.uniform(-1.0, 1.0, size=low.shape) * factor, low, high)
        obs, _, terminated, truncated, _ = env.step(action.astype(np.float32))
        frame(obs)
        if bool(terminated) or bool(truncated):
            reset()

    reset()
    return Runner(step, env.close)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="timed steps per task and side (default 200)")
    parser.add_argument("--render-size", type=int, nargs="+", default=[128], help="H or H W (default 128)")
    parser.add_argument("--tasks", nargs="+", default=["PushCube", "StackCube"], help="ManiSkill tasks")
    parser.add_argument("--chunks", type=int, default=4, help="alternating raw/gea chunks per task (default 4)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    size = as_render_size(args.render_size[0] if len(args.render_size) == 1 else args.render_size)

    rows = []
    for task in args.tasks:
        raw = raw_maniskill(task, size, args.seed)
        ours = gea_env(f"gea/ManiSkill-{task}-v0", size, args.seed)
        rows.append((f"ManiSkill {task}", args.steps, *compare(raw, ours, args.steps, args.chunks)))

    print(
        f"Random actions, base_camera RGB {size[0]}x{size[1]} rendered every step, same episodes on both sides, "
        f"CPU sim + CPU (lavapipe) render, {platform.machine()}, {os.cpu_count()} CPUs\n"
    )
    print("| env | steps | raw steps/s | gea env steps/s | gea / raw |")
    print("|---|---:|---:|---:|---:|")
    for name, steps, raw_rate, gea_rate in rows:
        print(f"| {name} | {steps} | {raw_rate:,.1f} | {gea_rate:,.1f} | {gea_rate / raw_rate:.2f} |")


if __name__ == "__main__":
    main()
