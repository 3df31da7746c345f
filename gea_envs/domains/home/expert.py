"""Shortest-path planners for HomePick / HomePlace / HomeNav (privileged state; not learned policies).

The paper's Habitat Pick / Place experts are RL policies trained on the simulator state and its
Nav expert is a shortest-path agent; ours are all planners. Each step the expert reads the true
state (robot pose, the task's geodesic distance field on the navigation grid) and emits the
same 3-dim action an agent sends:

1. Away from the goal: steer at the lowest-distance free cell within ``LOOKAHEAD`` (the field is
   a geodesic distance, so that cell lies along the shortest path), turning on the spot first
   when the heading is off by more than ``DRIVE_CONE``.
2. Within ``ACT_DIST`` of the target: turn to face it (the object, or the receptacle's nearest
   point), then grasp (Pick), release (Place) or stop (Nav).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from gea_envs.domains.home.sim import MAX_FORWARD, MAX_TURN, VIEW_HALF_ANGLE, bearing

if TYPE_CHECKING:
    from gea_envs.domains.home.env import HomeEnv

LOOKAHEAD = 4  # cells (0.4 m)
DRIVE_CONE = math.radians(25)
AIM = math.radians(4)  # face the target this precisely before acting


def steer(heading_error: float, distance: float) -> tuple[float, float]:
    """(forward, turn) in [-1, 1] towards a point ``distance`` away at ``heading_error``."""
    turn = float(np.clip(heading_error / MAX_TURN, -1.0, 1.0))
    # The turn happens before the drive within a step: drive only when the new heading is close.
    remaining = heading_error - turn * MAX_TURN
    forward = float(np.clip(distance / MAX_FORWARD, 0.0, 1.0)) if abs(remaining) < DRIVE_CONE else 0.0
    return forward, turn


def next_waypoint(grid: Any, field: np.ndarray, x: float, z: float) -> tuple[float, float] | None:
    """The free cell within ``LOOKAHEAD`` of (x, z) with the lowest distance-to-goal."""
    i, j = grid.cell_of(x, z)
    i0, i1 = max(i - LOOKAHEAD, 0), min(i + LOOKAHEAD + 1, grid.nx)
    j0, j1 = max(j - LOOKAHEAD, 0), min(j + LOOKAHEAD + 1, grid.nz)
    window = field[i0:i1, j0:j1]
    if not np.isfinite(window).any():
        return None
    a, b = np.unravel_index(int(np.argmin(window)), window.shape)
    return grid.position(i0 + int(a), j0 + int(b))


class HomeExpert:
    """The planner for one :class:`HomeEnv`; follows it across resets (it reads the live state)."""

    def __init__(self, env: HomeEnv):
        self.env = env

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        env = self.env
        sim, grid, field = env.sim, env.sim.grid, env.field
        assert grid is not None and field is not None
        x, z, heading = sim.pose
        gx, gz = env.goal_point()
        # Close by path, not only in a straight line (the target may be just behind a wall), and in
        # sight (from a doorway a jamb can hide it).
        if (math.hypot(gx - x, gz - z) <= _act_dist(env) and env.distance_to_goal() <= _act_dist(env) + 0.1
                and sim.line_of_sight(x, z, gx, gz)):
            return self.aim_then_act()
        waypoint = next_waypoint(grid, field, x, z)
        if waypoint is None:  # off the grid (never seen): head straight for the goal
            waypoint = (gx, gz)
        wx, wz = waypoint
        forward, turn = steer(bearing(heading, x, z, wx, wz), math.hypot(wx - x, wz - z))
        return np.array([forward, turn, 0.0], dtype=np.float32)

    def aim_then_act(self) -> np.ndarray:
        """Turn on the spot to face the goal point within ``AIM``, then grasp / release / stop."""
        env = self.env
        x, z, heading = env.sim.pose
        error = bearing(heading, x, z, *env.goal_point())
        if abs(error) > AIM:
            return np.array([0.0, np.clip(error / MAX_TURN, -1, 1), 0.0], dtype=np.float32)
        grip = -1.0 if env.kind == "place" else 1.0
        return np.array([0.0, 0.0, grip], dtype=np.float32)


def _act_dist(env: HomeEnv) -> float:
    from gea_envs.domains.home.env import ACT_DIST

    return ACT_DIST + 0.05  # the goal cells' own tolerance plus the grid's half cell


SIGHT = 6.0  # metres: a target farther than this counts as not seen (it is a few pixels at 128 px)
# Act on the straight-line distance the frame shows, just inside the grasp / place reach and HomeNav's
# success distance (both 1.0 m); the planner's geodesic test can send it round the furniture from here.
SEEN_ACT_DIST = 0.95
SEARCH_TURNS = round(2 * math.pi / MAX_TURN)  # a full turn on the spot


def visible_target(env: HomeEnv) -> tuple[float, float] | None:
    """The target point the head camera shows now (inside the 60 degree cone, no wall between, within
    ``SIGHT``), or None. Place / Nav: a receptacle shows when its nearest point or its centre does."""
    sim = env.sim
    x, z, heading = sim.pose
    points = [env.goal_point()]
    if env.kind != "pick":
        points.append(sim.receptacle(env.target).rect.center)
    for tx, tz in points:
        if (math.hypot(tx - x, tz - z) <= SIGHT and abs(bearing(heading, x, z, tx, tz)) <= VIEW_HALF_ANGLE
                and sim.line_of_sight(x, z, tx, tz)):
            return tx, tz
    return None


class VisualServoExpert(HomeExpert):
    """A planner that acts on what the head camera shows whenever it can: data a memoryless policy can imitate.

    :class:`HomeExpert` steers along the shortest path from the first step, also while the target is
    out of view or when the path bends away from a target in view: each of those actions depends on
    state the camera does not show, so a policy that imitates it from the frame sees the same view
    labelled "turn left" in one episode and "turn right" in another (the imitation gap; Weihs et al.
    2021), and greedy decoding oscillates between the two. This expert:

    1. **target in view** (inside the 60 degree view cone, no wall between, within ``SIGHT``): turns
       towards the target itself and drives at it; once within ``SEEN_ACT_DIST`` in a straight line,
       aims, then grasps / releases / stops as :class:`HomeExpert` does;
    2. **not in view**: turns left on the spot, always the same way, for at most one full turn;
    3. falls back to :class:`HomeExpert`'s shortest path when the straight drive is blocked (the target
       is on the far side of its own receptacle, or round a corner; kept until it acts) or after a full
       turn without seeing the target (another room: HomeNav).

    It succeeds as often as :class:`HomeExpert` (``benchmarks/home_experts.py --expert visual``), in fewer steps
    on HomePick (it acts from the straight-line distance it sees) and more on HomePlace / HomeNav (the search).
    Collect with ``gea-collect --expert gea_envs.domains.home.expert:VisualServoExpert``.
    """

    def __init__(self, env: Any):
        super().__init__(getattr(env, "unwrapped", env))  # gea-collect's --expert module:callable passes gym.make's env
        self._episode = -1
        self._searched = 0
        self._detour = False

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        env, sim = self.env, self.env.sim
        if env.episode_id != self._episode:
            self._episode, self._searched, self._detour = env.episode_id, 0, False
        x, z, heading = sim.pose
        gx, gz = env.goal_point()
        seen = visible_target(env)
        if seen is not None and math.hypot(gx - x, gz - z) <= SEEN_ACT_DIST:
            return self.aim_then_act()
        if self._detour:
            return super().act(obs)
        if seen is None:
            if self._searched < SEARCH_TURNS:
                self._searched += 1
                return np.array([0.0, 1.0, 0.0], dtype=np.float32)
            return super().act(obs)
        self._searched = 0
        tx, tz = seen
        forward, turn = steer(bearing(heading, x, z, tx, tz), math.hypot(tx - x, tz - z))
        if forward > 0:
            new_heading = heading + turn * MAX_TURN
            step = forward * MAX_FORWARD
            if sim.collides(x + math.cos(new_heading) * step, z - math.sin(new_heading) * step):
                self._detour = True
                return super().act(obs)
        return np.array([forward, turn, 0.0], dtype=np.float32)
