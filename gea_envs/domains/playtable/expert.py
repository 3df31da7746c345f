"""Scripted PlayTable experts: per task a list of end-effector waypoints, followed with 7-dim actions.

The plan is made from the true simulator state at the episode's first action: grasp poses from
the block poses (the fingers close across a block's narrow side), handle and knob positions from
the joint states. Following it emits the same relative actions an agent sends: position and yaw
steps of at most ``POS_SCALE`` / ``ORN_SCALE`` towards the next waypoint, roll and pitch held at
zero, the gripper command of the waypoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gea_envs.domains.playtable import scene as sc
from gea_envs.domains.playtable.scene import BLOCKS, SceneState, Variant
from gea_envs.domains.playtable.tasks import Task, drawer_interior, free_table_spot, slider_spot

if TYPE_CHECKING:
    from gea_envs.domains.playtable.env import PlayTableEnv

SAFE_Z = 0.25  # travel height: above the door, the switch and the shelf walls
ROTATE_BY = math.radians(90)  # turn a block past the 60 degree threshold with margin for slip
YAW_CENTRE = 0.75  # middle of the reachable yaw range (joint 7's range is not symmetric about yaw 0)


@dataclass(frozen=True)
class Waypoint:
    """Go to ``pos`` / ``yaw`` with the gripper ``closed`` or open; then wait ``hold`` steps.

    Reached when the command is there and the real end effector is within ``tol`` m of it, or
    ``timeout`` steps after the command got there (a blocked push: the door at its stop), or
    when the command never gets there (held back at a stop) after ``100 + timeout`` steps.
    """

    pos: tuple[float, float, float]
    yaw: float
    closed: bool
    hold: int = 0
    tol: float = 0.01
    timeout: int = 25
    speed: float = 1.0  # fraction of the largest step: slow turns keep a held block from slipping


def grasp_yaw(color: str, block_yaw: float, turn: float = 0.0) -> float:
    """The gripper yaw that closes across the block's narrow side, keeping ``yaw .. yaw + turn`` reachable."""
    hx, hy, _ = BLOCKS[color].half
    period = math.pi / 2 if math.isclose(hx, hy) else math.pi
    candidates = [block_yaw + k * period for k in range(-4, 5)]
    return min(candidates, key=lambda yaw: abs(yaw + turn / 2 - YAW_CENTRE * bool(turn)))


def _pick(state: SceneState, color: str, yaw: float, approach_z: float = SAFE_Z) -> list[Waypoint]:
    x, y, z = state.blocks[color].pos
    return [
        Waypoint((x, y, approach_z), yaw, closed=False, tol=0.02),
        Waypoint((x, y, z + 0.05), yaw, closed=False, tol=0.01),
        Waypoint((x, y, z), yaw, closed=False, tol=0.006, hold=1),
        Waypoint((x, y, z), yaw, closed=True, hold=8),
    ]


def _release_and_leave(pos: tuple[float, float, float], yaw: float, up: float = 0.1) -> list[Waypoint]:
    x, y, z = pos
    return [Waypoint(pos, yaw, closed=False, hold=8), Waypoint((x, y, z + up), yaw, closed=False)]


def _push(start: tuple[float, float, float], end: tuple[float, float, float], yaw: float) -> list[Waypoint]:
    """Lower a closed gripper beside an object at ``start``, push it to ``end``, then lift it away."""
    sx, sy, sz = start
    ex, ey, ez = end
    return [
        Waypoint((sx, sy, max(SAFE_Z, sz + 0.08)), yaw, closed=True, tol=0.03),
        Waypoint((sx, sy, sz + 0.04), yaw, closed=True, tol=0.01),
        Waypoint(start, yaw, closed=True, tol=0.006),
        Waypoint(end, yaw, closed=True, tol=0.008, timeout=12),
        Waypoint((ex, ey, ez + 0.1), yaw, closed=True, tol=0.03),
    ]


def plan(task: Task, state: SceneState, variant: Variant, held: str | None) -> list[Waypoint]:
    """The waypoints that solve ``task`` from ``state``."""
    k, d, c = task.kind, task.direction, task.color
    if k == "drawer":
        front = sc.DRAWER_FRONT_X - state.drawer
        y, z = variant.drawer_y, sc.HANDLE_Z
        if d > 0:  # grasp the fin handle and pull it out
            x = front - 0.03
            return [
                Waypoint((x, y, 0.06), 0.0, closed=False, tol=0.02),
                Waypoint((x, y, z), 0.0, closed=False, tol=0.006, hold=1),
                Waypoint((x, y, z), 0.0, closed=True, hold=8),
                Waypoint((x - 0.15, y, z), 0.0, closed=True, timeout=10),
                *_release_and_leave((x - 0.15, y, z), 0.0, up=0.15),
            ]
        # Push the front panel beside the handle (its end is too close to the robot when open),
        # on the side away from the robot's centre, until 2 cm short of shut: the hand must stay
        # clear of the table's edge.
        side_y = y + math.copysign(0.065, y)
        z = sc.HANDLE_Z - 0.015
        return _push((front - 0.0175 - 0.012, side_y, z), (sc.DRAWER_FRONT_X - 0.02 - 0.0175, side_y, z), 0.0)
    if k == "slider":
        fin_y = variant.cabinet_y - sc.DOOR_TRAVEL / 2 + state.door
        x, z = sc.DOOR_X + sc.DOOR_THICK / 2, sc.CABINET_FLOOR_Z + sc.DOOR_HEIGHT + 0.015
        return _push((x, fin_y - d * 0.05, z), (x, fin_y + d * 0.16, z), 0.0)
    if k == "bulb":
        sx, sy = variant.switch_xy
        knob_x = sx - sc.SWITCH_TRAVEL / 2 + state.switch
        end_knob = sx + d * sc.SWITCH_TRAVEL / 2
        reach = sc.SWITCH_KNOB[0] + 0.0175
        return _push((knob_x - d * (reach + 0.012), sy, 0.035), (end_knob - d * (reach - 0.004), sy, 0.035), 0.0)
    if k == "led":
        bx, by = variant.button_xy
        return [
            Waypoint((bx, by, 0.1), 0.0, closed=True, tol=0.02),
            # Press until the fingertips are below the registering depth (60 % of the travel).
            Waypoint((bx, by, sc.BUTTON_TOP - sc.BUTTON_TRAVEL + 0.009), 0.0, closed=True, hold=2, tol=0.004,
                     timeout=15),
            Waypoint((bx, by, 0.1), 0.0, closed=True),
        ]
    if k == "rotate":
        assert c is not None
        yaw = grasp_yaw(c, state.blocks[c].yaw, d * ROTATE_BY)
        x, y, z = state.blocks[c].pos
        return [
            *_pick(state, c, yaw),
            Waypoint((x, y, z + 0.015), yaw, closed=True),
            Waypoint((x, y, z + 0.015), yaw + d * ROTATE_BY, closed=True, tol=0.008, speed=0.5),
            Waypoint((x, y, z + 0.003), yaw + d * ROTATE_BY, closed=True),
            *_release_and_leave((x, y, z + 0.003), yaw + d * ROTATE_BY),
        ]
    if k == "push":
        assert c is not None
        x, y, _ = state.blocks[c].pos
        reach = max(BLOCKS[c].half[:2]) + 0.0175 + 0.015
        z = 0.02
        return _push((x, y - d * reach, z), (x, y + d * 0.13, z), math.pi / 2)
    if k == "lift":
        assert c is not None
        yaw = grasp_yaw(c, state.blocks[c].yaw)
        x, y, z = state.blocks[c].pos
        approach = 0.05 if task.source == "drawer" else SAFE_Z
        return [*_pick(state, c, yaw, approach), Waypoint((x, y, z + 0.12), yaw, closed=True, hold=10)]
    if k == "place":
        assert held is not None
        z = BLOCKS[held].half[2] + 0.012
        yaw = 0.0
        if task.source == "slider":
            x, y = slider_spot(variant, state.door)
            z += sc.CABINET_FLOOR_Z
            hover = SAFE_Z
        else:
            (x0, _), _ = drawer_interior(variant, state.drawer)
            x, y = x0 + 0.06, variant.drawer_y
            z += sc.DRAWER_FLOOR_Z
            hover = 0.06
        ee = state.ee_pos
        return [
            Waypoint((ee[0], ee[1], SAFE_Z), yaw, closed=True, tol=0.03),
            Waypoint((x, y, SAFE_Z), yaw, closed=True, tol=0.02),
            Waypoint((x, y, hover), yaw, closed=True, tol=0.02),
            Waypoint((x, y, z), yaw, closed=True, tol=0.008),
            *_release_and_leave((x, y, z), yaw, up=0.15),
        ]
    if k == "push_into":
        # The block standing in front of the open drawer: push it over the table's edge.
        edge = np.array([sc.TABLE_X[0], variant.drawer_y])
        color = min(BLOCKS, key=lambda b: float(np.linalg.norm(state.blocks[b].pos[:2] - edge)))
        x, y, _ = state.blocks[color].pos
        reach = max(BLOCKS[color].half[:2]) + 0.0175 + 0.015
        return _push((x + reach, y, 0.02), (sc.TABLE_X[0] - 0.13, y, 0.02), 0.0)
    if k in ("stack", "unstack"):
        if k == "stack":
            upper, lower = "red", "pink"
            lx, ly, lz = state.blocks[lower].pos
            target = (lx, ly, lz + BLOCKS[lower].half[2] + BLOCKS[upper].half[2] + 0.008)
        else:
            upper = max(BLOCKS, key=lambda b: state.blocks[b].pos[2])
            tx, ty = free_table_spot(state, variant, exclude=upper)
            target = (tx, ty, BLOCKS[upper].half[2] + 0.008)
        yaw = grasp_yaw(upper, state.blocks[upper].yaw)
        x, y, z = state.blocks[upper].pos
        return [
            *_pick(state, upper, yaw),
            Waypoint((x, y, z + 0.1), yaw, closed=True, tol=0.02),
            Waypoint((target[0], target[1], target[2] + 0.1), yaw, closed=True, tol=0.01),
            Waypoint(target, yaw, closed=True, tol=0.006),
            *_release_and_leave(target, yaw),
        ]
    raise ValueError(f"no expert for task kind {k!r}")


class PlayTableExpert:
    """Follows the task's waypoint plan; re-plans at each new episode of the env."""

    def __init__(self, env: PlayTableEnv):
        self.env = env
        self._episode = -1
        self._plan: list[Waypoint] = []
        self._index = 0
        self._steps = 0  # steps spent on the current waypoint
        self._arrived = 0  # of which with the command at the waypoint

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        env = self.env
        if env.start_state is None:
            raise RuntimeError("reset the env before asking the expert for an action")
        if self._episode != env.episode_id:
            self._episode = env.episode_id
            self._plan = plan(env.task, env.start_state, env.variant, env.held)
            self._index, self._steps, self._arrived = 0, 0, 0
        sim = env.sim
        while self._index < len(self._plan) - 1 and self._reached(self._plan[self._index], sim):
            self._index, self._steps, self._arrived = self._index + 1, 0, 0
        wp = self._plan[self._index]
        action = np.zeros(7, dtype=np.float32)
        action[:3] = np.clip((np.array(wp.pos) - sim.target_pos) / sc.POS_SCALE, -wp.speed, wp.speed)
        action[3:5] = np.clip(-sim.target_rpy[:2] / sc.ORN_SCALE, -1.0, 1.0)
        action[5] = np.clip((wp.yaw - sim.target_rpy[2]) / sc.ORN_SCALE, -wp.speed, wp.speed)
        action[6] = -1.0 if wp.closed else 1.0
        return action

    def _reached(self, wp: Waypoint, sim: sc.PlayTableSim) -> bool:
        commanded = (np.linalg.norm(np.array(wp.pos) - sim.target_pos) < 1e-4
                     and abs(wp.yaw - sim.target_rpy[2]) < 1e-3 and sim.gripper_closed == wp.closed)
        self._steps += 1
        self._arrived += commanded
        near = commanded and np.linalg.norm(np.array(wp.pos) - sim.ee_pos()) < wp.tol
        # A command that cannot get there (the wind-up guard holds it back at a stop) times out too.
        return (self._arrived > wp.hold and near) or self._arrived > wp.timeout or self._steps > 100 + wp.timeout
