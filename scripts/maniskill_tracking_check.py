"""State-only check of the ManiSkill plan-tracking expert (no rendering, so ~10x faster than the gea env).

For each episode: plan with ManiSkill's motion-planning solution on a ``pd_joint_pos`` copy (as
``MotionPlanningExpert`` does), then drive a second, ``pd_joint_delta_pos`` copy with the tracking
action (planned target - joint position) / 0.1 rad, clipped, and report the plan's and the tracked
episode's success step and the number of clipped steps. On the tasks in ``ms.REPLAN``
(PlugCharger) the targets come from the re-planning expert instead (``ms.ReplanningTracker`` on the
driven copy, as the gea env's expert runs it); ``--expert plan`` tracks the reset plan on every
task, i.e. the expert before re-planning, for comparisons on the same episodes.

``--tokenizer DIR`` also drives the plan a second time with every action passed through the action
tokenizer (``decode(encode(action))``, as ``benchmarks/tokenizer_closed_loop.py`` does on the
rendering env), and reports both. ``--seeds closed-loop`` uses that benchmark's episodes
(``episode_seed(0, "maniskill", task, i)`` in the split's seed range) instead of the split's first
seeds; with ``--split train`` these are ``gea-collect``'s attempts (run seed 0), so
``--save-actions FILE.npz`` (the tracked episodes that succeed, their actions alone) holds the
actions ``gea-collect --benchmark maniskill`` records for those attempts, without rendering; the
tokenizer trainer reads such a file as ``--data``. ``--noise S`` adds a run with Gaussian noise
(std ``S`` action units) on the arm entries of every tracking action: how much error a task
tolerates. ``--json FILE`` writes every episode's results, with the per-step action change
(``errors``: mean |change| of the arm entries at each step) of the transformed runs.

Usage::

    OMP_NUM_THREADS=1 python scripts/maniskill_tracking_check.py PickCube 3 [--max-steps 200] \\
        [--tokenizer runs/tokenizer/continuous-small] [--seeds closed-loop] [--split test] \\
        [--start 0] [--noise 0.02] [--save-actions FILE.npz] [--json FILE] [--expert auto|plan]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import gea_envs
from gea_api.seeding import episode_seed
from gea_envs.domains import maniskill as ms

Transform = Callable[[np.ndarray], np.ndarray]


def plan_episode(task: str, sim_seed: int, planner: ms._ActionRecorder, solve: Any) -> list[np.ndarray]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            solve(planner, seed=sim_seed, debug=False, vis=False)
        except Exception as err:  # noqa: BLE001 (the planner raises bare errors; the episode then fails)
            print(f"{task} {sim_seed}: planning failed: {err}", file=sys.stderr)
    return planner.actions or [np.append(planner.unwrapped.agent.robot.get_qpos()[0, :7].cpu().numpy(), 1.0)]


Targets = Callable[[int], np.ndarray]  # env step -> the expert's pd_joint_pos target for it


def track_plan(plan: list[np.ndarray] | None, sim_seed: int, sim: Any, max_steps: int, planned_start: np.ndarray,
               transform: Transform | None = None, replan: ms.Replan | None = None) -> dict[str, Any]:
    """Success step (None: none within ``max_steps``), clipped steps, the start state's gap to the
    planning copy's and the largest action change ``transform`` made (the tokenizer's error).

    The targets are the reset plan's (``plan``), or, with ``replan``, the re-planning expert's
    (``ms.ReplanningTracker`` on this sim, as ``MotionPlanningExpert`` runs it)."""
    sim.reset(seed=sim_seed)
    gap = float(np.abs(ms.sim_state(sim) - planned_start).max())
    if replan is not None:
        tracker = ms.ReplanningTracker(sim, replan)
        targets: Targets = tracker.target
    else:
        assert plan is not None
        targets = lambda step: plan[min(step, len(plan) - 1)]  # noqa: E731
    step_size = ms.arm_step_size(sim)
    success, clipped, worst, errors, actions = None, 0, 0.0, [], []
    for step in range(max_steps):
        target = targets(step)
        # float64 as MotionPlanningExpert._track: the same actions as gea-collect's, bit for bit
        raw = (target[:7] - sim.agent.robot.get_qpos()[0, :7].cpu().numpy().astype(np.float64)) / step_size
        clipped += bool(np.any(np.abs(raw) > 1))
        action = np.append(np.clip(raw, -1, 1), target[7]).astype(np.float32)
        if transform is not None:
            sent = transform(action)
            worst = max(worst, float(np.abs(sent - action).max()))
            errors.append(round(float(np.abs(sent[:7] - action[:7]).mean()), 5))
            action = sent
        actions.append(action)
        _, _, _, _, info = sim.step(action)
        if bool(info["success"]):
            success = step + 1
            break
    out = dict(success=success, clipped=clipped, start_gap=gap, max_abs_change=round(worst, 4),
               mean_abs_change=round(float(np.mean(errors)), 5) if errors else 0.0, errors=errors,
               actions=np.asarray(actions, np.float32))
    if replan is not None and tracker.failure:
        out["planning_failed"] = tracker.failure
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("task", choices=sorted(ms.TASKS))
    parser.add_argument("episodes", type=int)
    parser.add_argument("--max-steps", type=int, default=200)
    parser.add_argument("--split", default="test")
    parser.add_argument("--seeds", choices=("first", "closed-loop"), default="first",
                        help="the split's first seeds, or tokenizer_closed_loop.py's episodes (default first)")
    parser.add_argument("--tokenizer", help="also run every action through this action tokenizer")
    parser.add_argument("--start", type=int, default=0, help="first episode index (default 0)")
    parser.add_argument("--noise", type=float, help="also run with Gaussian noise of this std on the arm actions")
    parser.add_argument("--save-actions", help="write the successful tracked episodes' actions to this .npz")
    parser.add_argument("--json", help="write every episode's results (and per-step action changes) here")
    parser.add_argument("--expert", choices=("auto", "plan"), default="auto",
                        help="auto: the domain's expert (re-planning on the tasks in ms.REPLAN); "
                             "plan: track the reset plan on every task (the expert before re-planning)")
    args = parser.parse_args(argv)
    task = ms.TASKS[args.task]
    replan = ms.REPLAN.get(args.task) if args.expert == "auto" else None
    solve = ms.load_solution(task.solution)
    planner = ms._ActionRecorder(ms.make_maniskill_sim(task.env_id, "state"))
    sim = gym.make(task.env_id, obs_mode="state", control_mode="pd_joint_delta_pos", sim_backend="cpu",
                   reconfiguration_freq=1).unwrapped
    seeds = gea_envs.benchmark_config("maniskill").splits[args.split]
    transform: Transform | None = None
    if args.tokenizer:
        import torch

        from gea_agent.tokenizer import ActionTokenizer

        torch.set_num_threads(1)
        tokenizer = ActionTokenizer.load(args.tokenizer)
        transform = lambda a: tokenizer.decode(tokenizer.encode(a, "maniskill"), "maniskill")  # noqa: E731
    runs: dict[str, Transform | None] = {"tracked": None}
    if transform is not None:
        runs["tokenized"] = transform
    if args.noise:
        noise_rng = np.random.default_rng(0)
        scale = np.append(np.full(7, args.noise), 0.0)
        runs["noisy"] = lambda a: np.clip(a + noise_rng.standard_normal(8) * scale, -1, 1).astype(np.float32)
    wins = dict.fromkeys(runs, 0)
    saved: list[tuple[str, int, np.ndarray]] = []
    records: list[dict[str, Any]] = []
    for index in range(args.start, args.start + args.episodes):
        began = time.perf_counter()
        if args.seeds == "first":
            sim_seed = seeds.start + index
        else:
            sim_seed = seeds.start + episode_seed(0, "maniskill", args.task, index) % (seeds.stop - seeds.start)
        plan = plan_episode(args.task, sim_seed, planner, solve)
        out: dict[str, Any] = dict(plan_success=planner.first_success)
        for name, fn in runs.items():
            result = track_plan(plan, sim_seed, sim, args.max_steps, planner.initial_state, fn, replan)
            wins[name] += result["success"] is not None
            actions = result.pop("actions")
            if name == "tracked" and result["success"] is not None:
                saved.append((args.task, index, actions))
            out[name] = result
        records.append(dict(episode=index, sim_seed=sim_seed, **out))
        shown = {k: {n: x for n, x in v.items() if n != "errors"} if isinstance(v, dict) else v for k, v in out.items()}
        print(f"{args.task} {args.split} episode {index} (sim seed {sim_seed}): {shown} "
              f"({time.perf_counter() - began:.1f} s)", flush=True)
    print(f"{args.task}: " + ", ".join(f"{name} {wins[name]}/{args.episodes}" for name in runs))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(dict(task=args.task, split=args.split, seeds=args.seeds, expert=args.expert, wins=wins,
                           episodes=records), handle)
    if args.save_actions:
        if saved:
            from gea_agent.tokenizer.train import write_action_file

            write_action_file(args.save_actions, "maniskill", saved)
            print(f"saved {len(saved)} episodes ({sum(len(a) for _, _, a in saved)} actions) to {args.save_actions}")
        else:
            print("no successful episode: nothing saved")
    return 0


if __name__ == "__main__":
    sys.exit(main())
