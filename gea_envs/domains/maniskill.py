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

PlugCharger inserts with 0.5 mm of clearance, and a plan made once at reset fails under small
action errors (the charger a little off in the hand, and the insertion planned for where it should
have been misses). In ``pd_joint_delta_pos`` its expert therefore *re-plans* (``REPLAN``,
:class:`ReplanningTracker`): the solution's stages (reach, grasp, carry, align, insert) run one
after the other on the live env, each planned when it starts (the mplib planner of ManiSkill's
``PandaArmMotionPlanningSolver``) from the joint targets and object poses the env has then; the
charger is aligned in front of the receptacle from where it actually is, and a jammed insertion
backs out and tries again. PegInsertionSide (3 mm of clearance) re-plans the same way since
session 13 (grasp, carry the peg in front of the hole, align it from where it is in the hand, push
in, back out and retry), which also solves the episodes whose reset plan fails or runs past 200
steps. The three cube tasks track their reset plan as before.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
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


# -- re-planning (closed-loop) programs for the insertion tasks ---------------------------------
GRIPPER_OPEN, GRIPPER_CLOSED = 1.0, -1.0
GRIP_STEPS = 6  # control steps the gripper is given to close (as ManiSkill's solutions do)
FINGER_LENGTH = 0.025  # grasp depth below the object's top face (m)
DOWN = np.array([0.0, 0.0, -1.0])  # top-down approach


IK_TOLERANCE = 1e-6  # pose error (m, rad) at which a path's end is called exact
MAX_END_SHIFT = 0.05  # radians: a joint correction of a path's end beyond this is an IK jump, not drift
MAX_LINE_SHIFT = 0.3  # radians: the longest joint move planned as a straight joint line (a short push)


class PlanningFailed(RuntimeError):
    """mplib found no screw motion to a stage's pose (the episode then holds the arm where it is)."""


@dataclass
class LivePlanner:
    """ManiSkill's screw-motion planner, asked for one stage at a time from the live env's joints.

    ``solver`` is a ``PandaArmMotionPlanningSolver`` on the live (``pd_joint_delta_pos``) env; only
    its mplib planner is used, from the robot's current joint positions: nothing is stepped.
    The targets it yields are ``pd_joint_pos`` actions (7 joint angles + gripper), as ``solve`` sends.
    """

    sim: Any
    solver: Any
    qpos_step: float = 0.1  # mplib's default
    gripper: float = GRIPPER_OPEN
    last: np.ndarray | None = None  # the arm's last joint target (radians)

    @classmethod
    def on(cls, sim: Any, speed: float, qpos_step: float = 0.1) -> LivePlanner:
        require("mplib", "maniskill", "ManiSkill's motion-planning expert")
        from mani_skill.examples.motionplanning.panda.motionplanner import PandaArmMotionPlanningSolver

        solver = PandaArmMotionPlanningSolver(
            sim, debug=False, vis=False, base_pose=sim.agent.robot.pose, visualize_target_grasp_pose=False,
            print_env_info=False, joint_vel_limits=speed, joint_acc_limits=speed,
        )
        return cls(sim, solver, qpos_step)

    def move(
        self, pose: Any, hold_steps: int = 0, pace: float = 1.0, accel: float | None = None
    ) -> Iterator[np.ndarray]:
        """The screw path to the TCP pose ``pose`` from where the arm is now, then its end ``hold_steps`` more.

        ``pace`` (and ``accel``, default ``pace``) scale the planner's joint velocity (acceleration)
        limits for this move. The path is mplib's screw motion (in Jacobian steps of ``qpos_step``
        radians), bent to end exactly on the pose (:meth:`_end_exactly_at`): on PlugCharger's 0.3 m
        carry mplib's own path ended ~4.5 mm off, against a clearance of 0.5 mm."""
        qpos = self.sim.agent.robot.get_qpos().cpu().numpy()[0]
        goal = np.concatenate([pose.p, pose.q])
        step = self.sim.control_timestep
        planner = self.solver.planner
        limits = planner.joint_vel_limits, planner.joint_acc_limits
        planner.joint_vel_limits, planner.joint_acc_limits = limits[0] * pace, limits[1] * (accel or pace)
        try:
            result = self._screw(goal, qpos, step)
        finally:
            planner.joint_vel_limits, planner.joint_acc_limits = limits
        path = np.asarray(result["position"], dtype=np.float64)
        if len(path) == 0:  # a move shorter than one control step: TOPP returns no waypoint
            path = qpos[None, :7]
        path = self._end_exactly_at(path, goal, qpos)
        for i in range(len(path) + hold_steps):
            self.last = path[min(i, len(path) - 1)]
            yield np.append(self.last, self.gripper).astype(np.float32)

    def commanded(self) -> Any:
        """The TCP pose of the joint target last handed out (world frame); before any, the TCP's own.

        The arm rests a little below its target (the held object's weight against the drive's
        stiffness), so a correction computed from the actual TCP would re-command about the
        target it already had; corrections are applied to this pose instead."""
        import sapien

        if self.last is None:
            return pose_of(self.sim.agent.tcp)
        planner = self.solver.planner
        joints = np.concatenate([self.last, self.sim.agent.robot.get_qpos().cpu().numpy()[0, 7:]])
        planner.pinocchio_model.compute_forward_kinematics(joints)
        local = planner.pinocchio_model.get_link_pose(planner.link_name_2_idx[self.solver.MOVE_GROUP])
        return pose_of(self.sim.agent.robot) * sapien.Pose(local[:3], local[3:])

    def _screw(self, goal: np.ndarray, qpos: np.ndarray, step: float) -> dict[str, Any]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # mplib also fails a path whose last Jacobian step happens to fall under 1e-4 (and any
            # move that short): a slightly different step length ends it elsewhere.
            for qpos_step in (self.qpos_step, self.qpos_step * 1.13, self.qpos_step * 0.87):
                try:
                    result = self.solver.planner.plan_screw(goal, qpos, qpos_step=qpos_step, time_step=step)
                except RuntimeError as err:  # toppra: "Fail to parameterize path" (a tiny path, mostly)
                    result = {"status": str(err)}
                if result["status"] == "Success":
                    break
            else:
                return self._joint_line(goal, qpos, step, result["status"])
        return result

    def _joint_line(self, goal: np.ndarray, qpos: np.ndarray, step: float, why: str) -> dict[str, Any]:
        """Where mplib finds no screw path (it also fails some short, collision-free pushes): a straight
        line in joint space to the pose's inverse kinematics, time-parameterised as mplib does. Over the
        few centimetres of an insertion that is straight in space too, to second order."""
        planner = self.solver.planner
        link = planner.link_name_2_idx[self.solver.MOVE_GROUP]
        local = planner.transform_goal_to_wrt_base(goal)
        joints, converged, _ = planner.pinocchio_model.compute_IK_CLIK(link, local, qpos, [], eps=IK_TOLERANCE)
        shift = np.asarray(joints[:7]) - qpos[:7]
        if not converged or np.abs(shift).max() > MAX_LINE_SHIFT:
            raise PlanningFailed(f"no screw motion to {np.round(goal, 4)} ({why}) and no nearby inverse kinematics")
        line = qpos[None, :7] + np.linspace(0.0, 1.0, 11)[:, None] * shift[None]
        try:
            _, position, *_ = planner.TOPP(line, step)
        except RuntimeError:  # toppra cannot time a path this short: cover it in steps of <= 0.02 rad
            steps = max(1, int(np.ceil(np.abs(shift).max() / 0.02)))
            position = qpos[None, :7] + np.linspace(0.0, 1.0, steps + 1)[1:, None] * shift[None]
        return {"status": "Success", "position": position}

    def _end_exactly_at(self, path: np.ndarray, goal: np.ndarray, qpos: np.ndarray) -> np.ndarray:
        """``path`` bent so that it ends at the inverse kinematics of ``goal`` (world frame).

        mplib's screw path drifts off the pose it was asked for (it integrates a spatial twist with
        a Jacobian taken at the TCP, so a rotation also shifts it: ~0.5 mm at a 0.1 degree correction;
        and open loop, in steps). The endpoint error is spread linearly over the path; where the
        inverse kinematics (seeded at the path's end) fails or lands far away, the path is kept."""
        model, link = self.solver.planner.pinocchio_model, self.solver.planner.link_name_2_idx[self.solver.MOVE_GROUP]
        seed = np.concatenate([path[-1], qpos[7:]])
        local = self.solver.planner.transform_goal_to_wrt_base(goal)
        joints, converged, _ = model.compute_IK_CLIK(link, local, seed, [], eps=IK_TOLERANCE)
        shift = np.asarray(joints[:7]) - path[-1]
        if not converged or np.abs(shift).max() > MAX_END_SHIFT:
            return path
        ramp = np.arange(1, len(path) + 1)[:, None] / len(path)
        return path + ramp * shift

    def grip(self, state: float, steps: int = GRIP_STEPS) -> Iterator[np.ndarray]:
        """Hold the arm at its last target (before any, where it is) while the gripper opens or closes."""
        self.gripper = state
        hold = self.sim.agent.robot.get_qpos()[0, :7].cpu().numpy() if self.last is None else self.last
        for _ in range(steps):
            yield np.append(hold, state).astype(np.float32)


def pose_of(entity: Any) -> Any:
    """A batch-of-one ManiSkill pose (or an actor's) as a ``sapien.Pose``."""
    return getattr(entity, "pose", entity).sp


def tcp_moving(plan: LivePlanner, held: Any, target: Any) -> Any:
    """The TCP pose to command so that the ``held`` actor moves to ``target``, keeping the grip it has
    *now*: the commanded pose moved by the actor's remaining error (world frame), which cancels the
    offset between commanded and actual pose while it stays the same."""
    return target * pose_of(held).inv() * plan.commanded()


def top_grasp(sim: Any, extents: np.ndarray, centre: Any) -> Any:
    """A top-down grasp of a box (``extents`` in m, its pose ``centre``), fingers closing along the
    box axis nearest to the TCP's current closing direction (ManiSkill's OBB grasp helper)."""
    import trimesh
    from mani_skill.examples.motionplanning.base_motionplanner.utils import compute_grasp_info_by_obb

    box = trimesh.primitives.Box(extents=extents, transform=centre.to_transformation_matrix())
    closing_now = pose_of(sim.agent.tcp).to_transformation_matrix()[:3, 1]
    info = compute_grasp_info_by_obb(box, approaching=DOWN, target_closing=closing_now, depth=FINGER_LENGTH)
    return sim.agent.build_grasp_pose(DOWN, info["closing"], info["center"])


ALIGN_TRIES = 4  # corrections of a pose before going on regardless
INSERT_TRIES = 3  # pushes of the charger into the receptacle (a jammed one backs out and re-aligns)
SUCCESS_DISTANCE = 5e-3  # PlugCharger's own success radius (m)
FAST = 1.4  # pace of the free-space moves, relative to the solution's speed
FAST_ACCEL = 3.0  # and of their accelerations


def pose_gap(a: Any, b: Any) -> tuple[float, float]:
    """Distance (m) and rotation angle (rad) between two poses."""
    rel = a.inv() * b
    return float(np.linalg.norm(rel.p)), float(2 * np.arccos(min(1.0, abs(float(rel.q[0])))))


@dataclass(frozen=True)
class Tolerance:
    """How far a held object may sit off its target and still count as aligned: across the target's
    x axis (the insertion axis of PlugCharger's goal), along it (m), and in rotation (rad)."""

    across: float
    along: float
    angle: float

    def holds(self, held: Any, target: Any) -> bool:
        rel = target.inv() * held
        _, angle = pose_gap(held, target)
        return bool(np.linalg.norm(rel.p[1:]) <= self.across and abs(rel.p[0]) <= self.along and angle <= self.angle)


def align_held(plan: LivePlanner, held: Any, target: Any, tolerance: Tolerance) -> Iterator[np.ndarray]:
    """Move the held object to ``target`` again from where it is now, until it is within
    ``tolerance`` (the grip and the executed actions leave it a little off), at most ``ALIGN_TRIES`` times."""
    for _ in range(ALIGN_TRIES):
        if tolerance.holds(pose_of(held), target):
            return
        yield from plan.move(tcp_moving(plan, held, target), hold_steps=3)


def pick_from_above(plan: LivePlanner, grasp: Any) -> Iterator[np.ndarray]:
    """Reach 5 cm above ``grasp`` (a TCP pose), go down to it and close the gripper, at FAST pace."""
    import sapien

    yield from plan.move(grasp * sapien.Pose([0, 0, -0.05]), pace=FAST, accel=FAST_ACCEL)
    yield from plan.move(grasp, pace=FAST, accel=FAST_ACCEL)
    yield from plan.grip(GRIPPER_CLOSED)


def plug_charger(sim: Any, plan: LivePlanner) -> Iterator[np.ndarray]:
    """Grasp the charger's base (tilted 15 degrees, so the fingers clear the receptacle), carry it
    5 cm in front of the receptacle, bring its prongs to 2 mm before the sockets, align them there
    from where the charger actually is, and push in slowly along the receptacle's axis; a push that
    jams backs out to the entry, re-aligns and tries again. Every pose after the grasp is computed
    when its stage starts, from the charger's pose at that moment."""
    import sapien
    from transforms3d.euler import euler2quat

    grasp = top_grasp(sim, np.asarray(sim._base_size) * 2, pose_of(sim.charger_base_pose))
    grasp = grasp * sapien.Pose(q=euler2quat(0, np.deg2rad(15), 0))
    # Free-space moves at 1.4 x the solution's speed (0.7 of the joint limits: ~0.9 action units
    # a step at most, unclipped), to leave time in 200 steps for the aligning and a second push.
    yield from pick_from_above(plan, grasp)
    goal = pose_of(sim.goal_pose)
    prong = 2 * sim._peg_size[0]  # how far the prongs go in
    front, entry = goal * sapien.Pose([-0.05, 0, 0]), goal * sapien.Pose([-prong - 2e-3, 0, 0])
    yield from plan.move(tcp_moving(plan, sim.charger, front), hold_steps=2, pace=FAST, accel=FAST_ACCEL)
    yield from align_held(plan, sim.charger, front, Tolerance(5e-4, 2e-3, np.deg2rad(0.5)))
    started = goal * sapien.Pose([-prong + 2e-3, 0, 0])  # the prongs 2 mm into the sockets
    for _ in range(INSERT_TRIES):
        yield from plan.move(tcp_moving(plan, sim.charger, entry), pace=FAST, accel=FAST_ACCEL)
        # The prongs enter with 0.5 mm of clearance a side: aligned means 0.1 mm across the axis.
        yield from align_held(plan, sim.charger, entry, Tolerance(1e-4, 1e-3, np.deg2rad(0.1)))
        # Start the prongs in, slowly; only once they are in (past the sockets' face), push home.
        # A jammed start presses 2 mm against the face, not 18, and backs out to re-align.
        yield from plan.move(tcp_moving(plan, sim.charger, started), hold_steps=2, pace=0.5)
        if (goal.inv() * pose_of(sim.charger)).p[0] < -prong + 1e-3:
            continue
        yield from plan.move(tcp_moving(plan, sim.charger, goal), hold_steps=2, pace=0.5)
        if pose_gap(pose_of(sim.charger), goal)[0] <= SUCCESS_DISTANCE:
            return


PEG_ENTRY = 0.01  # m: the peg's head this far before the hole's face when it is aligned
PEG_STAGES = (0.015,)  # m: depths into the hole at which the peg stops and is re-aligned before going on
PEG_PAST = 0.01  # m: how far past the hole's centre the push aims (success needs the head 15 mm before it)


def peg_insertion_side(sim: Any, plan: LivePlanner) -> Iterator[np.ndarray]:
    """Grasp the peg top-down behind its middle (ManiSkill's solution's grasp), carry it in front of
    the hole, align it there from where the peg actually is, start it into the hole and align it
    again there (a peg pushed straight in from outside tilts against the hole's wall and jams ~1 cm
    short), then push it home along the hole's axis; a push that jams backs out and tries again.
    Every pose after the grasp is computed when its stage starts, from the peg's pose at that
    moment (the reset plan computes the insertion from where the peg *should* be in the hand)."""
    import sapien

    half = sim.peg_half_sizes[0].cpu().numpy().astype(np.float64)  # half length, radius, radius
    grasp = top_grasp(sim, half * 2, pose_of(sim.peg))
    grasp = grasp * sapien.Pose([-max(0.05, half[0] / 2 + 0.01), 0, 0])
    yield from pick_from_above(plan, grasp)
    goal = pose_of(sim.goal_pose)  # the peg's pose with its head at the hole's centre
    clearance = float(sim.box_hole_radii[0]) - half[1]
    entry = goal * sapien.Pose([-half[0] - PEG_ENTRY, 0, 0])  # the hole's face is half a peg before its centre
    # The head enters with `clearance` (3 mm) a side; a tilt of the peg moves its head by up to
    # its length x the angle, so the angle tolerance is a third of the clearance over the length.
    aligned = Tolerance(clearance / 6, 3e-3, clearance / 3 / (2 * half[0]))
    inside = Tolerance(clearance / 6, 3e-3, np.pi)  # in the hole, its wall sets the angle
    for _ in range(INSERT_TRIES):
        yield from plan.move(tcp_moving(plan, sim.peg, entry), hold_steps=2, pace=FAST, accel=FAST_ACCEL)
        yield from align_held(plan, sim.peg, entry, aligned)
        for depth in PEG_STAGES:
            stage = goal * sapien.Pose([-half[0] + depth, 0, 0])
            yield from plan.move(tcp_moving(plan, sim.peg, stage), hold_steps=2, pace=0.5)
            yield from align_held(plan, sim.peg, stage, inside)
        yield from plan.move(tcp_moving(plan, sim.peg, goal * sapien.Pose([PEG_PAST, 0, 0])), hold_steps=2, pace=0.5)
        if bool(sim.has_peg_inserted()[0][0]):
            return


@dataclass(frozen=True)
class Replan:
    program: Callable[[Any, LivePlanner], Iterator[np.ndarray]]
    speed: float  # the fraction of the joints' velocity and acceleration limits the solution plans with
    qpos_step: float = 0.01  # mplib's screw integration step (radians), see LivePlanner.move


# The tasks whose pd_joint_delta_pos expert re-plans each stage (the others track the reset plan).
REPLAN: dict[str, Replan] = {
    "PlugCharger": Replan(plug_charger, 0.5),
    "PegInsertionSide": Replan(peg_insertion_side, 0.75),  # the solution's speed
}


class ReplanningTracker:
    """A task program's ``pd_joint_pos`` targets for one episode of the live env, a stage at a time.

    ``target(step)`` advances the program until it has produced ``step + 1`` targets (so plan time
    is env time, as for the reset plan) and returns the last; a stage's poses and path are computed
    when the program reaches it, i.e. from the env's state after the previous stage's last step.
    After the program ends, or where a stage found no path, it holds its last target.
    """

    def __init__(self, sim: Any, replan: Replan):
        self.sim = sim
        self.targets: list[np.ndarray] = []
        self.failure: str | None = None
        planner = LivePlanner.on(sim, replan.speed, replan.qpos_step)
        self._program: Iterator[np.ndarray] | None = replan.program(sim, planner)

    def target(self, step: int) -> np.ndarray:
        while len(self.targets) <= step and self._program is not None:
            try:
                self.targets.append(next(self._program))
            except StopIteration:
                self._program = None
            except PlanningFailed as err:
                self._program, self.failure = None, str(err)
        if not self.targets:  # the first stage failed: stay put, gripper open
            self.targets.append(np.append(self.sim.agent.robot.get_qpos()[0, :7].cpu().numpy(), 1.0))
        return self.targets[min(step, len(self.targets) - 1)]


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

    On the tasks in ``REPLAN`` the ``pd_joint_delta_pos`` expert is closed loop in the task too: a
    :class:`ReplanningTracker` on the env itself supplies the targets, each stage planned when it
    starts from the env's state then (``replanning`` is True, ``targets`` grows as the episode runs,
    and ``plan_success_step`` is ``None``: there is no plan made at reset to compare with).
    """

    def __init__(self, env: ManiSkillEnv):
        self.env = env
        self.solve = load_solution(env.task.solution)
        self._planner = _ActionRecorder(make_maniskill_sim(env.task.env_id, "state"))
        self.tracking = env.control_mode != PLAN_CONTROL_MODE
        self.replan = REPLAN.get(env.embodiment.task) if self.tracking else None
        self.replanning = self.replan is not None
        self._tracker: ReplanningTracker | None = None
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
        if self._tracker is not None:
            target = self._tracker.target(step)
        else:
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
        if self.replan is not None:
            self._tracker = ReplanningTracker(self.env.sim, self.replan)
            self.targets, self.plan_success_step = self._tracker.targets, None
            self._episode, self._given, self.clipped_steps = self.env.episode_id, 0, 0
            return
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
