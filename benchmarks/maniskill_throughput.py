"""Steps per second of raw ManiSkill 3 vs the gea env that wraps it, with the same rendering.

The companion of ``env_throughput.py`` (same ``Runner`` / ``compare``: 50 untimed warm-up steps
per side, then alternating raw / gea chunks so that a change in machine load hits both alike).
Both sides take the same random actions, render the ``base_camera`` RGB at ``--render-size`` every
step (CPU simulation, CPU rendering through Vulkan / lavapipe) and reset at episode end with the
same episode seeds:

* raw: ``gym.make("<Task>-v1", obs_mode="rgb", control_mode=MODE, sim_backend="cpu",
  render_backend="cpu", max_episode_steps=200)``, the same random draws turned into ManiSkill actions
  as the gea env does (``pd_joint_delta_pos``: as they are; ``pd_joint_pos``: joint targets, 4 rad per
  unit, clipped to the joint limits), and the camera frame taken out of its (torch) observation as a
  numpy array.
* wrapped: ``gym.make("gea/ManiSkill-<Task>-v0", split="train", control_mode=MODE)`` (sim seed =
  reset seed, 200-step limit), the same draws as its [-1, 1] actions.

Both sides run the same control mode (``--control-mode``, default the domain's, ``pd_joint_delta_pos``):
the mode changes what random actions do to the arm (small joint steps vs jumps anywhere in the
joint range) and so the contacts and the speed, so sides in different modes would not compare.

The ratio wrapped/raw is the share of raw throughput the common interface keeps (1.0 = no cost).

Usage:
    python benchmarks/maniskill_throughput.py [--steps 200] [--render-size 128] [--tasks PushCube StackCube] \\
        [--control-mode pd_joint_delta_pos pd_joint_pos]
"""

from __future__ import annotations

import argparse
import os
import platform

import gymnasium as gym
import numpy as np
from env_throughput import Runner, compare

import gea_envs  # noqa: F401  (registers gea/*)
from gea_envs.core import as_render_size
from gea_envs.domains.maniskill import CONTROL_MODES

MAX_STEPS = 200  # the gea benchmark's episode limit, given to the raw env too


def raw_maniskill(task: str, size: tuple[int, int], seed: int, control_mode: str) -> Runner:
    from gea_envs.domains.maniskill import ARM_RADIANS, CAMERA, TASKS

    env = gym.make(
        TASKS[task].env_id,
        obs_mode="rgb",
        control_mode=control_mode,
        sim_backend="cpu",
        render_backend="cpu",
        sensor_configs={"height": size[0], "width": size[1]},
        max_episode_steps=MAX_STEPS,
    )
    low, high = env.action_space.low, env.action_space.high
    # pd_joint_delta_pos takes the [-1, 1] draw as it is (ManiSkill scales it to +-0.1 rad itself).
    factor = np.full(low.shape, ARM_RADIANS if control_mode == "pd_joint_pos" else 1.0)
    factor[-1] = 1.0  # the gripper
    rng = np.random.default_rng(seed)
    episode = [seed]

    def frame(obs: dict) -> np.ndarray:
        return obs["sensor_data"][CAMERA]["rgb"][0].cpu().numpy()

    def reset() -> None:
        frame(env.reset(seed=episode[0])[0])
        episode[0] += 1

    def step() -> None:
        # The same uniform [-1, 1] draw as the gea side, scaled as the gea env scales it (and clipped).
        action = np.clip(rng.uniform(-1.0, 1.0, size=low.shape) * factor, low, high)
        obs, _, terminated, truncated, _ = env.step(action.astype(np.float32))
        frame(obs)
        if bool(terminated) or bool(truncated):
            reset()

    reset()
    return Runner(step, env.close)


def gea_maniskill(task: str, size: tuple[int, int], seed: int, control_mode: str) -> Runner:
    """The gea env in ``control_mode`` under the same draws and episode seeds as :func:`raw_maniskill`."""
    env = gym.make(f"gea/ManiSkill-{task}-v0", split="train", render_size=size, control_mode=control_mode)
    rng = np.random.default_rng(seed)
    episode = [seed]

    def reset() -> None:
        env.reset(seed=episode[0])  # train split: sim seed = reset seed, as on the raw side
        episode[0] += 1

    def step() -> None:
        action = rng.uniform(-1.0, 1.0, size=env.action_space.shape).astype(np.float32)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            reset()

    reset()
    return Runner(step, env.close)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200, help="timed steps per task and side (default 200)")
    parser.add_argument("--render-size", type=int, nargs="+", default=[128], help="H or H W (default 128)")
    parser.add_argument("--tasks", nargs="+", default=["PushCube", "StackCube"], help="ManiSkill tasks")
    parser.add_argument("--chunks", type=int, default=4, help="alternating raw/gea chunks per task (default 4)")
    parser.add_argument("--control-mode", nargs="+", default=[CONTROL_MODES[0]], choices=CONTROL_MODES,
                        help=f"ManiSkill control mode(s), each run on both sides (default {CONTROL_MODES[0]})")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    size = as_render_size(args.render_size[0] if len(args.render_size) == 1 else args.render_size)

    rows = []
    for control_mode in args.control_mode:
        for task in args.tasks:
            raw = raw_maniskill(task, size, args.seed, control_mode)
            ours = gea_maniskill(task, size, args.seed, control_mode)
            rows.append((f"ManiSkill {task}", control_mode, args.steps,
                         *compare(raw, ours, args.steps, args.chunks)))

    print(
        f"Random actions, base_camera RGB {size[0]}x{size[1]} rendered every step, same episodes on both sides, "
        f"CPU sim + CPU (lavapipe) render, {platform.machine()}, {os.cpu_count()} CPUs\n"
    )
    print("| env | control mode (both sides) | steps | raw steps/s | gea env steps/s | gea / raw |")
    print("|---|---|---:|---:|---:|---:|")
    for name, control_mode, steps, raw_rate, gea_rate in rows:
        print(f"| {name} | {control_mode} | {steps} | {raw_rate:,.1f} | {gea_rate:,.1f} | {gea_rate / raw_rate:.2f} |")


if __name__ == "__main__":
    main()
