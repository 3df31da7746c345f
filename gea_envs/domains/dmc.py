"""DeepMind Control Suite (dm_control, MuJoCo): six standard pixel-based control tasks.

Pixels come from ``physics.render(h, w, camera_id=0)`` with shadows and MSAA off (4-5x faster on
CPU); actions are the task's continuous actuator commands (every task here is bounded to [-1, 1]);
episodes are the suite's own 1000 control steps (no action repeat). Splits are disjoint ranges
of the task's random seed (each reset equals ``suite.load(..., task_kwargs={"random": sim_seed})``),
which draws the initial state (and the target, for reacher). Success is the episode return reaching a per-task threshold
(``SUCCESS_RETURNS``); ``info["episode_return"]`` carries the return. No scripted expert.
"""

from __future__ import annotations

import os
from typing import Any, Unpack

import numpy as np

from gea_envs._deps import require
from gea_envs.core import (
    EmbodimentSpec,
    EnvOptions,
    ExpertUnavailableError,
    GEAEnv,
    SimStep,
)

os.environ.setdefault("MUJOCO_GL", "egl")
require("dm_control", "dmc", "the DeepMind Control Suite")
from dm_control import suite  # noqa: E402

# task -> (domain, task, embodiment, agent description, instruction)
TASKS = {
    "cartpole-swingup": (
        "cartpole", "swingup", "cart-pole",
        "a cart on a rail with an unactuated pole hinged on it",
        "swing the pole up from hanging down and balance it upright by pushing the cart",
    ),
    "reacher-easy": (
        "reacher", "easy", "two-link planar arm",
        "a planar arm with two joints and a fingertip",
        "move the fingertip of the arm into the red target",
    ),
    "finger-spin": (
        "finger", "spin", "planar finger",
        "a planar two-joint finger next to a body on a hinge",
        "spin the body on the hinge as fast as possible by flicking it with the finger",
    ),
    "walker-walk": (
        "walker", "walk", "planar biped",
        "a planar bipedal walker with a torso and two legs",
        "walk forward while keeping the torso upright and high",
    ),
    "cheetah-run": (
        "cheetah", "run", "planar cheetah",
        "a planar running robot with a torso and two legs",
        "run forward as fast as possible",
    ),
    "ball_in_cup-catch": (
        "ball_in_cup", "catch", "cup with a ball on a string",
        "a planar cup that moves in two dimensions, with a ball attached by a string",
        "swing the ball up and catch it in the cup",
    ),
}

# Success: the episode return (rewards in [0, 1] per step, 1000 steps) reaches this threshold, set
# at roughly 80-90% of the usual state-based expert (SAC / D4PG) returns of each task.
SUCCESS_RETURNS = {
    "cartpole-swingup": 750.0,
    "reacher-easy": 850.0,
    "finger-spin": 800.0,
    "walker-walk": 850.0,
    "cheetah-run": 600.0,
    "ball_in_cup-catch": 900.0,
}


def load_dmc_sim(task: str, seed: int) -> Any:
    """A dm_control suite env for ``task`` seeded with ``seed``, with fast CPU rendering."""
    domain, name = TASKS[task][:2]
    sim = suite.load(domain, name, task_kwargs={"random": seed})
    # Shadows and MSAA make CPU rendering 4-5x slower for no information the agent needs.
    sim.physics.model.vis.quality.shadowsize = 0
    sim.physics.model.vis.quality.offsamples = 0
    return sim


def dmc_spec(task: str, action_dim: int, benchmark: str = "dmc") -> EmbodimentSpec:
    _, _, embodiment, agent, _ = TASKS[task]
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="continuous control",
        embodiment=embodiment,
        action_type="continuous",
        control="joint torques",
        action_dim=action_dim,
        agent_description=agent,
        actions_description=f"{action_dim}-dim actuator commands, each in [-1, 1]",
        simulator="DeepMind Control Suite (MuJoCo)",
        camera="the task's default camera (camera 0)",
    )


class DMCEnv(GEAEnv):
    """One DeepMind Control Suite task on the common interface.

    Args:
        task: ``"<domain>-<task>"``, e.g. ``"walker-walk"``.
        split: ``"train"`` or ``"test"`` (disjoint ``task_kwargs["random"]`` seed ranges).
        render_size: camera image size (rendered natively, no resize).
    """

    def __init__(self, task: str, *, benchmark: str = "dmc", **options: Unpack[EnvOptions]):
        if task not in TASKS:
            raise ValueError(f"unknown dm-control task {task!r}; known: {sorted(TASKS)}")
        self.sim = load_dmc_sim(task, 0)
        spec = self.sim.action_spec()
        if not (np.all(spec.minimum == -1.0) and np.all(spec.maximum == 1.0)):
            raise ValueError(f"{task}: expected actions in [-1, 1], got [{spec.minimum}, {spec.maximum}]")
        super().__init__(dmc_spec(task, int(spec.shape[0]), benchmark), **options)
        self.success_return = SUCCESS_RETURNS[task]
        self.episode_return = 0.0

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        # Reseeding the task's RandomState equals loading the suite with task_kwargs={"random":
        # sim_seed} (same initial state and frame, tested), without rebuilding the model (~0.1 s).
        self.sim.task.random.seed(sim_seed)
        self.sim.reset()
        self.episode_return = 0.0
        return TASKS[self.embodiment.task][4]

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        step = self.sim.step(np.asarray(action, dtype=np.float64))
        reward = float(step.reward or 0.0)
        self.episode_return += reward
        # dm_control episodes only end at the time limit (discount stays 1): a truncation.
        return SimStep(
            reward,
            terminated=False,
            truncated=bool(step.last()),
            success=self.episode_return >= self.success_return,
            info={"episode_return": self.episode_return},
        )

    def _render_sim(self) -> np.ndarray:
        height, width = self.render_size
        return np.ascontiguousarray(self.sim.physics.render(height, width, camera_id=0))

    def make_expert(self) -> Any:
        raise ExpertUnavailableError(
            "dm-control ships no scripted expert; train an SB3 SAC expert on the privileged state "
            "(gea-baselines train --benchmark dmc --task T --algo sac --observation state --out DIR) and "
            "use it as --agent sb3:DIR / gea-collect --expert sb3:DIR (docs/baselines.md)"
        )

    def privileged_state(self) -> np.ndarray:
        """The suite's own state observation (positions, velocities, ...), flattened in its order."""
        parts = self.sim.task.get_observation(self.sim.physics).values()
        return np.concatenate([np.asarray(v, np.float32).ravel() for v in parts])

    def close(self) -> None:
        self.sim.close()
