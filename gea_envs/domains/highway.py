"""highway-env: autonomous driving tasks seen from a top-down RGB view, with text or vector actions.

Tasks (highway-env 1.12 classes; the ``ConnectedLane*`` variants are the ``-v1``/``-v2`` ids whose
neighbour-vehicle detection follows connected lanes):

* ``highway-fast`` (``highway-fast-v0``), ``merge`` (``merge-v1``), ``roundabout``
  (``roundabout-v1``): discrete meta-actions "change lane left", "idle", "change lane right",
  "faster", "slower";
* ``intersection`` (``intersection-v2``): longitudinal meta-actions only ("slower", "idle", "faster");
* ``racetrack`` (``racetrack-v1``): a 1-dim steering command in [-1, 1] (speed is fixed);
* ``parking`` (``parking-v0``): a 2-dim [acceleration, steering] command in [-1, 1].

The image is the simulator's own top-down rendering, drawn at ``render_size`` with a per-task zoom
(``ZOOM``, pixels per metre at 128 px). Splits are disjoint seed ranges of the scene generator
(traffic, goal spot). Success per task is in ``TASKS`` / ``docs/domains.md``. Expert: a rule-based
autopilot for the meta-action tasks (IDM + MOBIL decisions, filtered by a short collision
prediction), a lane-following steering controller for racetrack, and for parking a Dubins path
into the goal spot tracked by pure pursuit (``highway_parking.ParkingExpert``).
"""

from __future__ import annotations

import copy
import os
import tempfile
from typing import Any, Unpack

import numpy as np

from gea_envs._deps import require
from gea_envs.core import (
    EmbodimentSpec,
    EnvOptions,
    GEAEnv,
    SimStep,
    as_render_size,
    missing_config_error,
    resize_rgb,
)

# pygame (highway-env's renderer) needs a video driver even offscreen; keep it quiet and headless.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("XDG_RUNTIME_DIR", tempfile.gettempdir())
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
require("highway_env", "highway", "highway-env")
from highway_env.envs.common.graphics import EnvViewer  # noqa: E402
from highway_env.envs.highway_env import HighwayEnvFast  # noqa: E402
from highway_env.envs.intersection_env import ConnectedLaneIntersectionEnv  # noqa: E402
from highway_env.envs.merge_env import ConnectedLaneMergeEnv  # noqa: E402
from highway_env.envs.parking_env import ParkingEnv  # noqa: E402
from highway_env.envs.racetrack_env import ConnectedLaneRacetrackEnv  # noqa: E402
from highway_env.envs.roundabout_env import ConnectedLaneRoundaboutEnv  # noqa: E402
from highway_env.vehicle.behavior import IDMVehicle  # noqa: E402

from gea_envs.domains.highway_parking import ParkingExpert  # noqa: E402

# task -> (simulator class, instruction, success definition)
TASKS: dict[str, tuple[type, str, str]] = {
    "highway-fast": (
        HighwayEnvFast,
        "drive fast on the highway, in the right lanes where possible, without colliding with any "
        "other vehicle until the time is up",
        "no collision until the time limit (30 s)",
    ),
    "merge": (
        ConnectedLaneMergeEnv,
        "drive along the highway past the on-ramp at a high speed, making room for the merging "
        "vehicles, without any collision",
        "the end of the merge section is reached without a collision",
    ),
    "roundabout": (
        ConnectedLaneRoundaboutEnv,
        "enter the roundabout, drive through it towards your exit at a good speed and avoid "
        "colliding with the other vehicles",
        "no collision until the time limit (11 s), having driven at least 60 m",
    ),
    "intersection": (
        ConnectedLaneIntersectionEnv,
        "cross the intersection and take your exit, controlling your speed so as not to collide "
        "with the crossing traffic",
        "the exit is reached without a collision within the time limit (13 s)",
    ),
    "racetrack": (
        ConnectedLaneRacetrackEnv,
        "steer the car to follow the race track, staying in your lane and avoiding the other cars",
        "no collision and never off the track until the time limit (300 s)",
    ),
    "parking": (
        ParkingEnv,
        "park the car in the goal parking spot, facing the right way, without hitting anything",
        "the car reaches the goal spot with the goal heading (highway-env's is_success)",
    ),
}

# Pixels per metre at a 128-px frame (scaled with the frame size), so that the view shows the
# traffic that matters: ~64 m around the ego car on roads, the whole lot for parking.
ZOOM = {
    "highway-fast": 2.0,
    "merge": 2.0,
    "roundabout": 2.0,
    "intersection": 1.5,
    "racetrack": 2.0,
    "parking": 1.5,
}

ROUNDABOUT_MIN_DISTANCE = 60.0  # [m]

META_ACTION_TEXT = {
    "LANE_LEFT": "change lane left",
    "IDLE": "idle",
    "LANE_RIGHT": "change lane right",
    "FASTER": "faster",
    "SLOWER": "slower",
}
CONTINUOUS_DESCRIPTION = {
    "racetrack": "1-dim steering command in [-1, 1] (-1 = full left, 1 = full right; speed is fixed)",
    "parking": "2-dim [acceleration, steering] commands, each in [-1, 1]",
}


def make_highway_sim(task: str, height: int, width: int) -> Any:
    """The raw highway-env env of ``task``, rendering offscreen at ``height`` x ``width``."""
    cls = TASKS[task][0]
    config = {
        "screen_width": width,
        "screen_height": height,
        "scaling": ZOOM[task] * min(height, width) / 128,
        "offscreen_rendering": True,
    }
    return cls(config=config, render_mode="rgb_array")


def render_highway_sim(sim: Any) -> np.ndarray:
    """One offscreen frame; highway-env draws nothing when SDL_VIDEODRIVER=dummy unless told to."""
    if sim.viewer is None:
        sim.viewer = EnvViewer(sim)
        sim.viewer.enabled = True  # EnvViewer disables itself under the dummy video driver
    frame = sim.render()
    # Otherwise the next step also draws every intermediate simulation frame (3-5x slower).
    sim.enable_auto_render = False
    return frame


def text_actions_of(sim: Any) -> tuple[str, ...]:
    return tuple(META_ACTION_TEXT[name] for _, name in sorted(sim.action_type.actions.items()))


def highway_spec(task: str, sim: Any, benchmark: str = "highway") -> EmbodimentSpec:
    common = dict(
        benchmark=benchmark,
        task=task,
        domain="autonomous driving",
        embodiment="car",
        agent_description="the green ego car, driving among other vehicles",
        simulator="highway-env",
        camera="top-down view following the ego car",
    )
    if task in CONTINUOUS_DESCRIPTION:
        return EmbodimentSpec(
            **common,
            action_type="continuous",
            control="steering" if task == "racetrack" else "acceleration and steering",
            action_dim=int(sim.action_space.shape[0]),
            actions_description=CONTINUOUS_DESCRIPTION[task],
        )
    actions = text_actions_of(sim)
    return EmbodimentSpec(
        **common,
        action_type="text",
        control="discrete meta-actions (lane changes and target speed changes)",
        text_actions=actions,
        actions_description=", ".join(actions),
    )


class HighwayEnv(GEAEnv):
    """One highway-env task on the common interface.

    Args:
        task: one of ``TASKS`` (``"highway-fast"``, ``"merge"``, ...).
        split: ``"train"`` or ``"test"``: disjoint seed ranges of the scene generator.
        render_size: frame size; the simulator draws it natively with a per-task zoom.
    """

    def __init__(self, task: str, *, benchmark: str = "highway", **options: Unpack[EnvOptions]):
        if task not in TASKS:
            raise ValueError(f"unknown highway-env task {task!r}; known: {sorted(TASKS)}")
        # The sim is built (at the frame size) before GEAEnv.__init__, to read its action type.
        render_size = options.get("render_size")
        if render_size is None:
            raise missing_config_error(type(self))
        self.sim = make_highway_sim(task, *as_render_size(render_size))
        self.sim.reset(seed=0)  # builds the action type (and so the spec) before the first episode
        super().__init__(highway_spec(task, self.sim, benchmark), **options)
        self.task = task
        self.distance = 0.0
        self._meta_actions: tuple[str, ...] = ()
        if self.embodiment.action_type == "text":
            self._meta_actions = tuple(name for _, name in sorted(self.sim.action_type.actions.items()))

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        self.sim.reset(seed=sim_seed)
        self.distance = 0.0  # [m] driven by the ego car (speed x policy period, summed)
        return TASKS[self.task][1]

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        sim_action = int(action) if self._meta_actions else np.asarray(action, dtype=np.float32)
        _, reward, terminated, truncated, info = self.sim.step(sim_action)
        self.distance += float(info.get("speed", 0.0)) / self.sim.config["policy_frequency"]
        crashed = bool(info.get("crashed", False))
        if self.task == "parking":
            success = bool(info.get("is_success", False))
        elif self.task == "merge":
            success = bool(terminated) and not crashed
        elif self.task == "intersection":
            success = bool(terminated) and not crashed and self.sim.has_arrived(self.sim.vehicle)
        elif self.task == "racetrack":
            success = self._time_up() and not terminated and self.sim.vehicle.on_road
        else:  # highway-fast, roundabout: survive until the time limit
            success = self._time_up() and not terminated
            if self.task == "roundabout":  # target speed 0 is allowed: waiting it out is no success
                success = success and self.distance >= ROUNDABOUT_MIN_DISTANCE
        extra = {"crashed": crashed, "speed": float(info.get("speed", 0.0)), "distance": self.distance}
        return SimStep(float(reward), bool(terminated), bool(truncated), success=success, info=extra)

    def _time_up(self) -> bool:
        """The simulator's clock reached its duration (float sums of 1/policy_frequency drift)."""
        config = self.sim.config
        return self.sim.time >= config["duration"] - 0.5 / config["policy_frequency"]

    def _noop_sim(self) -> bool:
        # highway-env's clock lives in the simulator: an invalid action spends one policy period.
        self.sim.time += 1 / self.sim.config["policy_frequency"]
        self.sim.steps += int(self.sim.config["simulation_frequency"] // self.sim.config["policy_frequency"])
        return bool(self.sim._is_truncated())

    def _render_sim(self) -> np.ndarray:
        return resize_rgb(render_highway_sim(self.sim), self.render_size)

    def make_expert(self) -> AutopilotExpert | LaneFollowingExpert | ParkingExpert:
        if self.embodiment.action_type == "text":
            return AutopilotExpert(self)
        if self.task == "racetrack":
            return LaneFollowingExpert(self)
        return ParkingExpert(self)

    def close(self) -> None:
        self.sim.close()


class AutopilotExpert:
    """Rule-based driver for the meta-action tasks, reading the true simulator state.

    Each decision ranks the meta-actions by what an IDM (speed) + MOBIL (lane change) driver would
    do (lane changes MOBIL rejects come last), then takes the first one that does not crash
    within ``HORIZON_S`` when simulated (then "idle") in a copy of the simulator; if all of them
    crash, the one that crashes latest.
    """

    HORIZON_S = 3.0
    ACCELERATE = 1.0  # [m/s2] IDM acceleration above which the target speed goes up
    BRAKE = -1.5  # [m/s2] and below which it goes down
    IDM = IDMVehicle  # the constants of highway-env's own IDM / MOBIL drivers

    def __init__(self, env: HighwayEnv):
        self.env = env

    # -- IDM / MOBIL ----------------------------------------------------------------------------
    def _idm(self, vehicle: Any, front: Any, desired_speed: float) -> float:
        idm = self.IDM
        acc = idm.COMFORT_ACC_MAX * (1 - (max(vehicle.speed, 0.0) / max(desired_speed, 1e-3)) ** idm.DELTA)
        if front is not None:
            gap = vehicle.lane_distance_to(front)
            dv = float(np.dot(vehicle.velocity - front.velocity, vehicle.direction))
            ab = -idm.COMFORT_ACC_MAX * idm.COMFORT_ACC_MIN
            desired_gap = idm.DISTANCE_WANTED + vehicle.speed * idm.TIME_WANTED + vehicle.speed * dv / (2 * np.sqrt(ab))
            acc -= idm.COMFORT_ACC_MAX * (desired_gap / max(gap, 1e-3)) ** 2
        return float(acc)

    def _lane_change(self, ego: Any, road: Any, top_speed: float) -> str | None:
        if "LANE_LEFT" not in self.env._meta_actions or ego.lane_index != ego.target_lane_index:
            return None
        front, _ = road.neighbour_vehicles(ego, ego.lane_index)
        current = self._idm(ego, front, top_speed)
        best, best_gain = None, self.IDM.LANE_CHANGE_MIN_ACC_GAIN
        for lane_index in road.network.side_lanes(ego.lane_index):
            if not road.network.get_lane(lane_index).is_reachable_from(ego.position):
                continue
            new_front, new_rear = road.neighbour_vehicles(ego, lane_index)
            if new_rear is not None:
                rear_speed = max(getattr(new_rear, "target_speed", new_rear.speed), new_rear.speed)
                if self._idm(new_rear, ego, rear_speed) < -self.IDM.LANE_CHANGE_MAX_BRAKING_IMPOSED:
                    continue
            gain = self._idm(ego, new_front, top_speed) - current
            # Keep right (highway-env rewards the right lanes) unless the left lane is clearly better.
            if lane_index[2] > ego.lane_index[2]:
                gain += 0.1
            if gain > best_gain:
                best, best_gain = lane_index, gain
        if best is None:
            return None
        return "LANE_LEFT" if best[2] < ego.lane_index[2] else "LANE_RIGHT"

    def _ranked_actions(self) -> list[str]:
        sim = self.env.sim
        if "LANE_LEFT" not in self.env._meta_actions:
            # Intersection: the time limit leaves little slack, so go as fast as the simulated
            # safety check allows (IDM's discrete-speed mapping dithers between stop and go).
            return ["FASTER", "IDLE", "SLOWER"]
        ego, road = sim.vehicle, sim.road
        speeds = ego.target_speeds
        top = float(speeds[-1])
        front, _ = road.neighbour_vehicles(ego, ego.lane_index)
        acc = self._idm(ego, front, top)
        if ego.lane_index != ego.target_lane_index:
            target_front, _ = road.neighbour_vehicles(ego, ego.target_lane_index)
            acc = min(acc, self._idm(ego, target_front, top))
        # IDM's acceleration -> a target-speed step: speed up while IDM has room to accelerate,
        # slow down when it brakes (a plain rounding of v + a*dt to the speed grid gets stuck at 0).
        at_top = ego.speed_index >= len(speeds) - 1
        if acc > self.ACCELERATE and not at_top:
            longitudinal = ["FASTER", "IDLE", "SLOWER"]
        elif acc < self.BRAKE:
            longitudinal = ["SLOWER", "IDLE", "FASTER"]
        else:
            longitudinal = ["IDLE", "SLOWER", "FASTER"]
        ranked = []
        lateral = self._lane_change(ego, road, top)
        if lateral is not None:
            ranked.append(lateral)
        ranked += [a for a in longitudinal if a in self.env._meta_actions]
        # Lane changes MOBIL turned down stay as fallbacks: better than a predicted crash.
        return ranked + [a for a in ("LANE_LEFT", "LANE_RIGHT") if a in self.env._meta_actions and a not in ranked]

    # -- safety check by simulation ----------------------------------------------------------
    def _crash_step(self, action: str) -> int | None:
        """Policy step at which ``action`` (then "idle") crashes in a copy of the simulator, or None."""
        sim = copy.deepcopy(self.env.sim)  # highway-env copies everything but the viewer
        idle = self.env._meta_actions.index("IDLE")
        first = self.env._meta_actions.index(action)
        for k in range(max(1, round(self.HORIZON_S * sim.config["policy_frequency"]))):
            _, _, terminated, truncated, _ = sim.step(first if k == 0 else idle)
            if sim.vehicle.crashed:
                return k
            if terminated or truncated:
                break
        return None

    def act(self, obs: dict[str, Any]) -> str:
        sim = self.env.sim
        if sim.vehicle is None or self.env.sim_seed is None:
            raise RuntimeError("reset the env before asking the expert for an action")
        latest: tuple[int, str] | None = None
        for action in self._ranked_actions():
            crash = self._crash_step(action)
            if crash is None:
                return META_ACTION_TEXT[action]
            if latest is None or crash > latest[0]:
                latest = (crash, action)
        assert latest is not None
        return META_ACTION_TEXT[latest[1]]


class LaneFollowingExpert:
    """Racetrack: pure-pursuit steering onto a lane centre, switching lanes to pass slower cars.

    The ego car's speed is fixed in this task, so the only way past a slower car is the other
    lane: when the car ahead in the target lane is closer than ``PASS_GAP`` and the other lane is
    freer ahead and clear behind, the target lane switches.
    """

    PASS_GAP = 25.0  # [m]
    REAR_CLEARANCE = 8.0  # [m]

    def __init__(self, env: HighwayEnv):
        self.env = env
        self._episode = -1
        self._lane_id = 0

    @staticmethod
    def _gaps(ego: Any, road: Any, lane_index: Any) -> tuple[float, float]:
        """Free distance ahead of and behind the ego car, measured along ``lane_index``."""
        lane = road.network.get_lane(lane_index)
        s_ego = lane.local_coordinates(ego.position)[0]
        front, rear = road.neighbour_vehicles(ego, lane_index)
        ahead = lane.local_coordinates(front.position)[0] - s_ego if front is not None else np.inf
        behind = s_ego - lane.local_coordinates(rear.position)[0] if rear is not None else np.inf
        return float(ahead), float(behind)

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        sim = self.env.sim
        if sim.vehicle is None or self.env.sim_seed is None:
            raise RuntimeError("reset the env before asking the expert for an action")
        ego, road = sim.vehicle, sim.road
        _from, _to, current_id = ego.lane_index
        if self._episode != self.env.episode_id:
            self._episode, self._lane_id = self.env.episode_id, current_id
        lane_ids = range(len(road.network.graph[_from][_to]))
        self._lane_id = min(self._lane_id, len(lane_ids) - 1)
        ahead, _ = self._gaps(ego, road, (_from, _to, self._lane_id))
        if ahead < self.PASS_GAP:
            for other in lane_ids:
                if other == self._lane_id:
                    continue
                other_ahead, other_behind = self._gaps(ego, road, (_from, _to, other))
                if other_ahead > ahead and other_behind > self.REAR_CLEARANCE:
                    self._lane_id = other
                    break
        lane = road.network.get_lane((_from, _to, self._lane_id))
        s, _ = lane.local_coordinates(ego.position)
        lookahead = max(5.0, 1.0 * ego.speed)
        delta = lane.position(s + lookahead, 0.0) - ego.position
        alpha = np.arctan2(delta[1], delta[0]) - ego.heading
        alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
        steering = np.arctan2(2 * ego.LENGTH * np.sin(alpha), lookahead)
        low, high = sim.action_type.steering_range
        action = 2 * (steering - low) / (high - low) - 1
        return np.array([np.clip(action, -1.0, 1.0)], dtype=np.float32)
