"""State-only check of the ManiSkill plan-tracking expert (no rendering, so ~10x faster than the gea env).

For each test-split episode: plan with ManiSkill's motion-planning solution on a ``pd_joint_pos``
copy (as ``MotionPlanningExpert`` does), then drive a second, ``pd_joint_delta_pos`` copy with the
tracking action (planned target - joint position) / 0.1 rad, clipped, and report the plan's and
the tracked episode's success step and the number of clipped steps.

Usage::

    OMP_NUM_THREADS=1 python scripts/maniskill_tracking_check.py PickCube 3 [--max-steps 200]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from typing import Any

import gymnasium as gym
import numpy as np

import gea_envs
from gea_envs.domains import maniskill as ms


def track_episode(task: str, sim_seed: int, planner: ms._ActionRecorder, solve: Any, sim: Any, max_steps: int) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            solve(planner, seed=sim_seed, debug=False, vis=False)
        except Exception as err:  # noqa: BLE001 (the planner raises bare errors; the episode then fails)
            print(f"{task} {sim_seed}: planning failed: {err}", file=sys.stderr)
    plan = planner.actions or [np.append(planner.unwrapped.agent.robot.get_qpos()[0, :7].cpu().numpy(), 1.0)]
    sim.reset(seed=sim_seed)
    gap = float(np.abs(ms.sim_state(sim) - planner.initial_state).max())
    step_size = ms.arm_step_size(sim)
    success, clipped = None, 0
    for step in range(max_steps):
        target = plan[min(step, len(plan) - 1)]
        raw = (target[:7] - sim.agent.robot.get_qpos()[0, :7].cpu().numpy()) / step_size
        clipped += bool(np.any(np.abs(raw) > 1))
        _, _, _, _, info = sim.step(np.append(np.clip(raw, -1, 1), target[7]).astype(np.float32))
        if bool(info["success"]):
            success = step + 1
            break
    return dict(start_gap=gap, plan_success=planner.first_success, tracked_success=success, clipped=clipped)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("task", choices=sorted(ms.TASKS))
    parser.add_argument("episodes", type=int)
    parser.add_argument("--max-steps", type=int, default=200)
    args = parser.parse_args(argv)
    task = ms.TASKS[args.task]
    solve = ms.load_solution(task.solution)
    planner = ms._ActionRecorder(ms.make_maniskill_sim(task.env_id, "state"))
    sim = gym.make(task.env_id, obs_mode="state", control_mode="pd_joint_delta_pos", sim_backend="cpu",
                   reconfiguration_freq=1).unwrapped
    start = gea_envs.benchmark_config("maniskill").splits["test"].start
    tracked = 0
    for index in range(args.episodes):
        began = time.perf_counter()
        out = track_episode(args.task, start + index, planner, solve, sim, args.max_steps)
        tracked += out["tracked_success"] is not None
        print(f"{args.task} test seed {index}: {out} ({time.perf_counter() - began:.1f} s)", flush=True)
    print(f"{args.task}: tracked expert {tracked}/{args.episodes}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
