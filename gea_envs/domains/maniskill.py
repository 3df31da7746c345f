"""ManiSkill 3 (SAPIEN, CPU simulation and CPU rendering): the paper's five table-top tasks.

RGB from each task's third-person ``base_camera`` (rendered natively at ``render_size`` through
Vulkan; with no GPU that is Mesa's lavapipe, see ``scripts/install-system-deps.sh``), one
instruction per task, continuous actions for a Franka Panda.

Control mode (``control_mode``): the paper's data used joint *velocity* control, so the default is
ManiSkill's relative ``pd_joint_delta_pos``: 7 arm-joint steps, each in [-1, 1] = +-0.1 rad from the
current joint position per control step (20 Hz, so +-2 rad/s: a velocity command integrated over
one step, held by the position drive), plus the gripper (absolute, 1 open, -1 closed, as ManiSkill
normalises it). ``pd_joint_pos`` stays available: 7 absolute arm-joint targets in units of 4 rad
(so [-1, 1] covers every joint's range; clipped to the joint limits) plus the same gripper; it is
what ManiSkill's motion-planning solutions drive. Splits are disjoint seed ranges; a seed draws the
object (and goal) positions, and for PegInsertionSide the peg and hole sizes too; every reset
rebuilds the scene, so an episode depends on its seed alone, not on the ones before. An episode
ends at ManiSkill's success (the ManiSkill2 protocol the paper follows).

Expert: ManiSkill's motion-planning ``solve(env, seed=...)`` plans *and executes* a whole episode
itself, in ``pd_joint_pos``. :class:`MotionPlanningExpert` runs it once per episode on a private,
state-only ``pd_joint_pos`` copy of the task reset with the same seed (checked to start from the
identical simulator state) and records the joint targets it sends. In ``pd_joint_delta_pos`` it
*tracks* that plan: at step ``t`` the arm action is (planned target ``t`` - current joint position)
/ 0.1 rad, clipped to [-1, 1], so an error (a perturbed or reconstructed action) is corrected at the
next step; unclipped, the drive target is the planned one, so the episode follows the plan. In
``pd_joint_pos`` it replays the targets open loop; the CPU simulation is deterministic, so the
replay reproduces the planned episode (and its success) exactly.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Unpack

import gymnasium as gym
import numpy as np

from gea_envs._deps import require
from gea_envs.core import EmbodimentSpec, EnvOptions, GEAEnv, SimStep

require("mani_skill", "maniskill", "ManiSkill")
import mani_skill.envs  # noqa: E402,F401  (registers the ManiSkill task ids)

PLAN_CONTROL_MODE = "pd_joint_pos"  # what the motion-planning solutions drive (see the module docstring)
CONTROL_MODES = ("pd_joint_delta_pos", "pd_joint_pos")  # the first is the default
CAMERA = "base_camera"
ARM_RADIANS = 4.0  # joint angle of an arm action of 1.0 (see JointScale)
# Largest simulator-state gap between the planning copy and the env at reset still called equal.
STATE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class ManiSkillTask:
    env_id: str
    solution: str  # the function's name in mani_skill.examples.motionplanning.panda.solutions
    instruction: str


TASKS: dict[str, ManiSkillTask] = {
    "StackCube": ManiSkillTask("StackCube-v1", "solveStackCube", "stack the red cube on top of the green cube"),
    "PegInsertionSide": ManiSkillTask(
        "PegInsertionSide-v1", "solvePegInsertionSide", "pick up the peg and insert it into the hole of the box"
    ),
    "PlugCharger": ManiSkillTask("PlugCharger-v1", "solvePlugCharger", "plug the charger into the receptacle"),
    "PushCube": ManiSkillTask("PushCube-v1", "solvePushCube", "push the blue cube onto the red and white target"),
    # ManiSkill hides PickCube's green goal marker from the sensor camera: the goal is not visible.
    "PickCube": ManiSkillTask("PickCube-v1", "solvePickCube", "pick up the red cube and move it to the goal position"),
}


CONTROL = {
    "pd_joint_delta_pos": (
        "relative joint position steps (joint velocity x one control step) + gripper (ManiSkill pd_joint_delta_pos)",
        "8-dim: the 7 arm joints' change from their current angles, in units of 0.1 radian per step, "
        "and the gripper (1 open, -1 closed)",
    ),
    "pd_joint_pos": (
        "joint position targets + gripper (ManiSkill pd_joint_pos)",
        "8-dim: target angles of the 7 arm joints in units of 4 radians (clipped to the joint limits) "
        "and the gripper (1 open, -1 closed)",
    ),
}


def check_control_mode(control_mode: str) -> str:
    if control_mode not in CONTROL_MODES:
        raise ValueError(f"ManiSkill control_mode {control_mode!r} is not supported; use one of {CONTROL_MODES}")
    return control_mode


def maniskill_spec(task: str, benchmark: str = "maniskill", control_mode: str = CONTROL_MODES[0]) -> EmbodimentSpec:
    control, actions = CONTROL[check_control_mode(control_mode)]
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="static manipulation",
        embodiment="Franka Panda arm",
        action_type="continuous",
        control=control,
        action_dim=8,
        agent_description="a Franka Emika Panda robot arm with a two-finger gripper on a table",
        actions_description=actions,
        simulator="ManiSkill 3 (SAPIEN)",
        camera="static third-person camera (base_camera) looking at the robot and the table",
    )


def make_maniskill_sim(
    env_id: str, obs_mode: str, size: tuple[int, int] | None = None, control_mode: str = PLAN_CONTROL_MODE
) -> Any:
    """A single-env CPU ManiSkill task in ``control_mode`` (the raw ``BaseEnv``, no wrappers).

    The TimeLimit wrapper ManiSkill adds is dropped: the episode limit is benchmarks.yaml's. The
    scene is rebuilt at every reset (``reconfiguration_freq=1``; ~0.2 s): PhysX keeps hidden state
    (contact caches) across plain resets, so the same seed and actions gave different outcomes
    depending on the episodes before (a planned PlugCharger insertion took 239 or 242 steps).
    """
    kwargs: dict[str, Any] = {"reconfiguration_freq": 1}
    if size is not None:
        kwargs["sensor_configs"] = {"height": size[0], "width": size[1]}
    try:
        env = gym.make(
            env_id, obs_mode=obs_mode, control_mode=control_mode, sim_backend="cpu", render_backend="cpu", **kwargs
        )
    except RuntimeError as err:
        # Mesa 22's lavapipe: 'Failed to find a supported physical device "cpu"'; no Vulkan driver at
        # all: 'vk::createInstanceUnique: ErrorIncompatibleDriver'.
        if any(sign in str(err).lower() for sign in ("physical device", "vulkan", "vk::")):
            raise RuntimeError(
                f"SAPIEN (ManiSkill) found no usable Vulkan device ({err}). On a machine without a GPU it "
                "needs Mesa >= 25 lavapipe: run scripts/install-system-deps.sh as root (docs/maniskill.md)"
            ) from err
        raise
    return env.unwrapped


class ManiSkillEnv(GEAEnv):
    """One ManiSkill 3 task on the common interface.

    Args:
        task: ``"StackCube"``, ``"PegInsertionSide"``, ``"PlugCharger"``, ``"PushCube"`` or ``"PickCube"``.
        split: ``"train"`` or ``"test"`` (disjoint seed ranges -> unseen object positions).
        render_size: ``base_camera`` image size (rendered natively, no resize).
        control_mode: ``"pd_joint_delta_pos"`` (default: relative joint steps) or ``"pd_joint_pos"``
            (absolute joint targets), see the module docstring.
    """

    def __init__(
        self,
        task: str,
        *,
        benchmark: str = "maniskill",
        control_mode: str = CONTROL_MODES[0],
        **options: Unpack[EnvOptions],
    ):
        super().__init__(maniskill_spec(task, benchmark, control_mode), **options)
        if task not in TASKS:
            raise ValueError(f"ManiSkill task {task!r} is not wired up; known: {sorted(TASKS)}")
        self.task = TASKS[task]
        self.control_mode = control_mode
        self.sim = make_maniskill_sim(self.task.env_id, "rgb", self.render_size, control_mode)
        self.scale = JointScale.of(self.sim.action_space, ARM_RADIANS if control_mode == "pd_joint_pos" else 1.0)
        self.initial_state: np.ndarray | None = None  # flat simulator state right after reset
        self._frame: np.ndarray | None = None

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        obs, _ = self.sim.reset(seed=sim_seed)
        self.initial_state = sim_state(self.sim)
        self._frame = camera_frame(obs)
        return self.task.instruction

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        obs, reward, terminated, _, info = self.sim.step(self.scale.to_sim(np.asarray(action)))
        self._frame = camera_frame(obs)
        success = bool(info["success"])
        return SimStep(float(reward), terminated=bool(terminated), truncated=False, success=success)

    def _render_sim(self) -> np.ndarray:
        if self._frame is None:
            raise RuntimeError("reset the env before rendering")
        return self._frame

    def make_expert(self) -> MotionPlanningExpert:
        return MotionPlanningExpert(self)

    def close(self) -> None:
        self.sim.close()


@dataclass(frozen=True)
class JointScale:
    """The map between the agent's [-1, 1] box and ManiSkill's action.

    ``pd_joint_delta_pos``: ManiSkill's own action is already [-1, 1] (it scales the arm to +-0.1 rad
    itself), so the factor is 1. ``pd_joint_pos``:
    arm targets are joint angles divided by ``ARM_RADIANS`` (4 rad, every Panda joint limit lies
    within +-3.76), the gripper entry is ManiSkill's own [-1, 1]; targets are then clipped to the
    joint limits (ManiSkill leaves raw joint targets unclipped). A power-of-two factor makes both
    directions exact in float32, so the expert's recorded joint targets reach the simulator
    bit for bit: with an affine map onto each joint's limits the rounding (~1e-7 rad) was enough
    to turn planned PlugCharger insertions into failures.
    """

    low: np.ndarray
    high: np.ndarray
    factor: np.ndarray

    @classmethod
    def of(cls, space: gym.spaces.Box, arm: float = ARM_RADIANS) -> JointScale:
        low, high = np.asarray(space.low, dtype=np.float32), np.asarray(space.high, dtype=np.float32)
        factor = np.full(low.shape, arm, dtype=np.float32)
        factor[-1] = 1.0  # the gripper
        if np.any(np.abs(np.concatenate([low, high])) > factor.max()):
            raise ValueError(f"joint limits {low}..{high} exceed +-{arm} (the arm's unit)")
        return cls(low, high, factor)

    def to_sim(self, action: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(action, dtype=np.float32) * self.factor, self.low, self.high)

    def to_agent(self, sim_action: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(sim_action, dtype=np.float32) / self.factor, -1.0, 1.0)


def camera_frame(obs: dict[str, Any]) -> np.ndarray:
    """The ``base_camera`` RGB of a (batch-of-one, torch) ManiSkill observation as uint8 HxWx3."""
    return np.ascontiguousarray(obs["sensor_data"][CAMERA]["rgb"][0].cpu().numpy())


def sim_state(sim: Any) -> np.ndarray:
    return sim.get_state()[0].cpu().numpy().astype(np.float64)


def load_solution(name: str) -> Callable[..., Any]:
    """One of ManiSkill's motion-planning solutions (imports mplib, which needs numpy 1.x)."""
    require("mplib", "maniskill", "ManiSkill's motion-planning expert")
    from mani_skill.examples.motionplanning.panda import solutions

    return getattr(solutions, name)


class _ActionRecorder(gym.Wrapper):
    """Passes ``solve``'s calls through to the planning copy, keeping every action it sends."""

    def __init__(self, sim: Any):
        super().__init__(sim)
        self.actions: list[np.ndarray] = []
        self.first_success: int | None = None
        self.initial_state: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> Any:
        out = self.env.reset(**kwargs)
        self.actions = []
        self.first_success: int | None = None
        self.initial_state = sim_state(self.env)
        return out

    def step(self, action: Any) -> Any:
        self.actions.append(np.asarray(action, dtype=np.float32).reshape(-1).copy())
        out = self.env.step(action)
        if self.first_success is None and bool(out[4]["success"]):
            self.first_success = len(self.actions)  # where the env's episode will end
        return out


def arm_step_size(sim: Any) -> float:
    """Radians of an arm action of 1.0 in ``pd_joint_delta_pos`` (ManiSkill's Panda: 0.1)."""
    config = sim.agent.controller.controllers["arm"].config
    if not (config.use_delta and config.normalize_action and np.allclose(config.lower, -np.asarray(config.upper))):
        raise ValueError(f"expected a normalised, symmetric delta arm controller, got {config}")
    return float(np.max(config.upper))


class MotionPlanningExpert:
    """ManiSkill's motion-planning solution, planned per episode on a ``pd_joint_pos`` copy.

    ``pd_joint_delta_pos`` (closed loop): at env step ``t`` the arm action is (planned joint target
    ``t`` - current joint position) in units of the controller's step size, clipped to [-1, 1]; the
    gripper entry is the planned one. ``pd_joint_pos`` (open loop): the planned targets themselves,
    which hold only if the expert's own actions drive the env from reset, so :meth:`act` checks
    that the env's step count equals the actions handed out. After the plan ends (or where
    planning failed part-way) the expert holds its last target. ``plan_success_step`` is the step
    at which the planned episode first succeeded on the planning copy (``None``: never), so the
    open-loop replay's outcome is known before it runs (tracking reproduces it while unclipped).
    """

    def __init__(self, env: ManiSkillEnv):
        self.env = env
        self.solve = load_solution(env.task.solution)
        self._planner = _ActionRecorder(make_maniskill_sim(env.task.env_id, "state"))
        self.tracking = env.control_mode != PLAN_CONTROL_MODE
        self.step_size = arm_step_size(env.sim) if self.tracking else ARM_RADIANS
        self._episode = -1
        self.targets: list[np.ndarray] = []  # the plan's pd_joint_pos actions (radians + gripper)
        self._given = 0
        self.clipped_steps = 0  # tracking steps of this episode whose arm action was clipped
        self.plan_success_step: int | None = None

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        if self.env.sim_seed is None or self.env.initial_state is None:
            raise RuntimeError("reset the env before asking the expert for an action")
        if self._episode != self.env.episode_id:
            self._make_plan()
        step = int(self.env.sim.elapsed_steps[0])
        if not self.tracking and step != self._given:
            raise RuntimeError(
                "the motion-planning expert replays an open-loop plan in pd_joint_pos: it must choose every "
                f"action of the episode (env is at step {step}, expert gave {self._given})"
            )
        target = self.targets[min(step, len(self.targets) - 1)]
        self._given += 1
        return self._track(target) if self.tracking else self.env.scale.to_agent(target)

    def _track(self, target: np.ndarray) -> np.ndarray:
        """The relative action that moves the arm's drive target to ``target`` (clipped)."""
        raw = (target[:7] - self._arm_qpos()) / self.step_size
        arm = np.clip(raw, -1.0, 1.0)
        self.clipped_steps += bool(np.any(arm != raw))
        return np.append(arm, target[7]).astype(np.float32)

    def _arm_qpos(self) -> np.ndarray:
        return self.env.sim.agent.robot.get_qpos()[0, :7].cpu().numpy().astype(np.float64)

    def _make_plan(self) -> None:
        seed = self.env.sim_seed
        self._planner.initial_state, self._planner.actions, self._planner.first_success = None, [], None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                # Returns -1 where a motion plan failed part-way; the actions sent so far are kept.
                self.solve(self._planner, seed=seed, debug=False, vis=False)
        except Exception as err:  # noqa: BLE001 (the planner raises bare errors; the episode then fails)
            warnings.warn(f"ManiSkill motion planning on {self.env.task.env_id} seed {seed}: {err}", stacklevel=3)
        if self._planner.initial_state is None:
            raise RuntimeError(f"ManiSkill motion planning on {self.env.task.env_id} seed {seed} never reset its env")
        gap = np.abs(self._planner.initial_state - self.env.initial_state).max()
        if gap > STATE_TOLERANCE:
            raise RuntimeError(f"planning copy of {self.env.task.env_id} seed {seed} starts {gap:.2e} off the env")
        self.plan_success_step = self._planner.first_success
        self.targets = self._planner.actions or [self._hold_target()]
        self._episode = self.env.episode_id
        self._given = 0
        self.clipped_steps = 0

    def _hold_target(self) -> np.ndarray:
        """Keep the arm where it is with the gripper open (nothing was planned at all)."""
        return np.append(self._arm_qpos(), 1.0).astype(np.float32)
