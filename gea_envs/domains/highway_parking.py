"""Scripted expert for highway-env ``parking``: a Dubins path into the goal spot, tracked by pure pursuit.

The lot (highway-env 1.12 ``ParkingEnv``) is empty but for its four walls: the spots are only
markings, so any path inside the walls is free. The car starts at the origin at rest with a random
heading; success (highway-env's ``is_success``) needs the car's centre near the spot's centre with
the spot's heading. The expert plans, once per episode, the shortest forward Dubins path (circle -
straight - circle, turning radius ``RADIUS``, above the car's minimum of ~5.6 m at full steering)
that stays inside the walls and ends ``PRE_GOAL`` metres before the goal on the spot's axis, then
a straight line through the goal. It follows that path with pure pursuit on the bicycle model
highway-env integrates (the car's centre turns with curvature ``2 sin(beta) / LENGTH``, where
``tan(beta) = tan(steering) / 2``), and slows down towards the goal. It reads the true simulator
state (car pose, goal pose), not the image. It replans from the current pose when the car is
further than ``REPLAN_DISTANCE`` from the path (a caller may step the env with other actions in
between). A planner rather than highway-env's SAC + HER recipe: the lot is empty and the success
test lenient, so geometry suffices, needs no training and ships no checkpoint.
"""

from __future__ import annotations

from typing import Any

import numpy as np

RADIUS = 7.0  # [m] planning turning radius
PRE_GOAL = 6.0  # [m] the straight final approach along the spot's axis
BEYOND_GOAL = 4.0  # [m] the path goes on past the goal so the lookahead point never runs out
SAMPLE = 0.25  # [m] spacing of the path's points
WALLS = (35.0, 21.0)  # [m] half-width and half-height of highway-env's lot walls
MARGIN = 3.5  # [m] kept between the path and a wall (the car's half-diagonal is ~2.7 m)
REPLAN_DISTANCE = 3.0  # [m]
LOOKAHEAD = (3.0, 0.5)  # lookahead distance = 3 m + 0.5 s x speed
SPEED = (2.0, 5.0, 0.5)  # [m/s] min and max target speed; target = 0.5 /s x distance to the goal
SPEED_GAIN = 2.0  # [1/s] acceleration = gain x speed error
SEARCH_WINDOW = 40  # path points searched ahead for the nearest one (so a loop is never skipped)


def _unit(heading: float) -> np.ndarray:
    return np.array([np.cos(heading), np.sin(heading)])


def _centre(point: np.ndarray, heading: float, turn: int) -> np.ndarray:
    """Centre of the turning circle through ``point`` (turn +1 = left, -1 = right)."""
    return point + RADIUS * turn * np.array([-np.sin(heading), np.cos(heading)])


def _arc(point: np.ndarray, heading: float, turn: int, length: float) -> np.ndarray:
    if length <= 1e-9:
        return np.zeros((0, 2))
    centre = _centre(point, heading, turn)
    s = np.linspace(0.0, length, int(np.ceil(length / SAMPLE)) + 1)[1:]
    headings = heading + turn * s / RADIUS
    return centre[None] + RADIUS * turn * np.stack([np.sin(headings), -np.cos(headings)], axis=1)


def _line(point: np.ndarray, heading: float, length: float) -> np.ndarray:
    if length <= 1e-9:
        return np.zeros((0, 2))
    s = np.linspace(0.0, length, int(np.ceil(length / SAMPLE)) + 1)[1:]
    return point[None] + s[:, None] * _unit(heading)[None]


def dubins_csc(
    start: np.ndarray, start_heading: float, end: np.ndarray, end_heading: float, turns: tuple[int, int]
) -> tuple[np.ndarray, float] | None:
    """Points and length of the circle-straight-circle Dubins path with the given turn directions
    (``(1, 1)`` = LSL, ``(-1, 1)`` = RSL, ...), or None where it does not exist."""
    t0, t1 = turns
    c0, c1 = _centre(start, start_heading, t0), _centre(end, end_heading, t1)
    d = c1 - c0
    distance = float(np.hypot(d[0], d[1]))
    if t0 == t1:  # outer tangent: the straight runs parallel to the centres' line
        straight, heading = distance, float(np.arctan2(d[1], d[0]))
    else:  # inner tangent: exists only when the circles do not overlap
        if distance < 2 * RADIUS:
            return None
        straight = float(np.sqrt(distance**2 - 4 * RADIUS**2))
        heading = float(np.arctan2(d[1], d[0]) + t0 * np.arctan2(2 * RADIUS, straight))
    first = (t0 * (heading - start_heading)) % (2 * np.pi) * RADIUS
    last = (t1 * (end_heading - heading)) % (2 * np.pi) * RADIUS
    parts = [_arc(start, start_heading, t0, first)]
    corner = parts[-1][-1] if len(parts[-1]) else start
    parts.append(_line(corner, heading, straight))
    corner = parts[-1][-1] if len(parts[-1]) else corner
    parts.append(_arc(corner, heading, t1, last))
    return np.concatenate(parts), first + straight + last


def inside_walls(points: np.ndarray) -> bool:
    return bool(np.all(np.abs(points[:, 0]) <= WALLS[0] - MARGIN) and np.all(np.abs(points[:, 1]) <= WALLS[1] - MARGIN))


def plan_parking_path(start: np.ndarray, heading: float, goal: np.ndarray, goal_heading: float) -> np.ndarray:
    """Points from ``start`` to past ``goal``: the shortest CSC Dubins path that keeps off the walls
    (the shortest of all if none does) to the pre-goal pose, then the spot's axis."""
    pre_goal = goal - PRE_GOAL * _unit(goal_heading)
    candidates = []
    for turns in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        path = dubins_csc(start, heading, pre_goal, goal_heading, turns)
        if path is not None:
            candidates.append((not inside_walls(path[0]), path[1], path[0]))
    _, _, points = min(candidates, key=lambda c: (c[0], c[1]))
    tail = _line(pre_goal, goal_heading, PRE_GOAL + BEYOND_GOAL)
    return np.concatenate([start[None], points, tail])


def pure_pursuit_steering(position: np.ndarray, heading: float, target: np.ndarray, length: float) -> float:
    """Steering angle [rad] that puts the car's centre on the arc through ``target``."""
    delta = target - position
    alpha = np.arctan2(delta[1], delta[0]) - heading
    curvature = 2 * np.sin(alpha) / max(float(np.hypot(delta[0], delta[1])), 1e-3)
    # highway-env's bicycle model: the centre's curvature is sin(beta) / (LENGTH / 2).
    beta = np.arcsin(np.clip(curvature * length / 2, -0.99, 0.99))
    return float(np.arctan(2 * np.tan(beta)))


class ParkingExpert:
    """Plans a Dubins path into the goal spot at the first action of each episode and tracks it."""

    def __init__(self, env: Any):
        self.env = env
        self._episode = -1
        self.path = np.zeros((0, 2))
        self._index = 0

    def _replan(self) -> None:
        car = self.env.sim.vehicle
        self.path = plan_parking_path(
            np.array(car.position, dtype=float), float(car.heading),
            np.array(car.goal.position, dtype=float), float(car.goal.heading),
        )
        self._index = 0

    def _target(self, position: np.ndarray, speed: float) -> np.ndarray:
        """The path point one lookahead distance past the nearest one (searched ahead only)."""
        gaps = np.linalg.norm(self.path[self._index:self._index + SEARCH_WINDOW] - position, axis=1)
        if gaps.min() > REPLAN_DISTANCE:
            self._replan()  # the new path starts at the car's position: its nearest point is 0
            gaps = np.zeros(1)
        self._index += int(np.argmin(gaps))
        ahead = np.linalg.norm(np.diff(self.path[self._index:], axis=0), axis=1).cumsum()
        lookahead = LOOKAHEAD[0] + LOOKAHEAD[1] * abs(speed)
        k = self._index + 1 + int(np.searchsorted(ahead, lookahead))
        return self.path[min(k, len(self.path) - 1)]

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        sim = self.env.sim
        if sim.vehicle is None or self.env.sim_seed is None:
            raise RuntimeError("reset the env before asking the expert for an action")
        if self._episode != self.env.episode_id:
            self._episode = self.env.episode_id
            self._replan()
        car = sim.vehicle
        position = np.asarray(car.position, dtype=float)
        target = self._target(position, float(car.speed))
        steering = pure_pursuit_steering(position, float(car.heading), target, car.LENGTH)
        low, high = sim.action_type.steering_range
        to_goal = float(np.linalg.norm(np.asarray(car.goal.position) - position))
        speed = float(np.clip(SPEED[2] * to_goal, SPEED[0], SPEED[1]))
        acc_low, acc_high = sim.action_type.acceleration_range
        acceleration = SPEED_GAIN * (speed - car.speed)
        action = [2 * (acceleration - acc_low) / (acc_high - acc_low) - 1, 2 * (steering - low) / (high - low) - 1]
        return np.clip(np.array(action, dtype=np.float32), -1.0, 1.0)
