"""``HomeEnv``: HomePick, HomePlace and HomeNav, the Habitat Pick / Place / Nav task definitions in a Miniworld home.

One env class, three benchmarks (``home_pick``, ``home_place``, ``home_nav`` in benchmarks.yaml):

- **HomePick** (``gea/HomePick-<object>-v0``, Habitat Pick): pick up the object named in the
  instruction. The robot starts within 2 m of it, facing its receptacle with N(0, 1.57) rad
  heading noise. Success: holding it (the episode ends). Failure (the episode ends): picking a
  wrong object, or more than ``MAX_COLLISIONS`` blocked motions.
- **HomePlace** (``gea/HomePlace-<receptacle>-v0``, Habitat Place): holding an object, place it
  on the named receptacle. Starts within 2 m of it, facing it with the same noise. Success: the
  object released onto that receptacle. Failure: released onto another receptacle or dropped on
  the floor, or excessive collisions.
- **HomeNav** (``gea/HomeNav-<receptacle>-v0``, Habitat Nav to a receptacle by name): start
  anywhere in the house. Success is judged **on the stop signal** (the third action dimension
  above 0.5), which ends the episode: the base within ``NAV_SUCCESS_DIST`` of the receptacle's
  footprint and facing it (its nearest point within the 30 degree half view cone). Running out of
  the 300 steps without stopping is a failure.

Action (all three): ``[forward velocity, angular velocity, grasp]`` in [-1, 1]; x 0.25 m and
x 20 degrees per step; grasp > 0.5 grasps (HomeNav: stops), < -0.5 releases, in between holds.
Rewards follow Habitat's dense pick / place rewards (see ``Rewards``); distances are geodesic
(shortest path on the navigation grid) from the base, because the robot has no arm.

Train and test splits are disjoint seed ranges, and the seed is the house's layout seed, so
every test episode is in a house layout never seen in training (the paper's "house"
generalisation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Unpack

import numpy as np

from gea_envs.core import EmbodimentSpec, EnvOptions, GEAEnv, SimStep
from gea_envs.domains.home.catalog import OBJECTS, RECEPTACLES
from gea_envs.domains.home.house import HouseLayout, Rect, generate_house
from gea_envs.domains.home.sim import HomeSim, bearing, heading_to, sample_slots
from gea_envs.domains.home.world import Placement

BENCHMARK_KINDS = {"home_pick": "pick", "home_place": "place", "home_nav": "nav"}
START_RADIUS = 2.0  # Habitat Pick / Place: the robot starts within 2 m of the target
HEADING_NOISE = 1.57  # N(0, 1.57) rad on the heading towards the receptacle (the GEA paper's value)
ACT_DIST = 0.85  # planners act from at most this far (REACH minus a margin)
NAV_SUCCESS_DIST = 1.0
MAX_COLLISIONS = 50  # "excessive collisions": blocked motions in one episode (Habitat counts contact force)
GRASP_ON, RELEASE_BELOW = 0.5, -0.5

PHRASINGS = {
    "pick": ("pick up the {}", "pick the {} up", "grab the {}", "find the {} and pick it up"),
    "place": ("place the object on the {}", "put what you are holding on the {}", "put it down on the {}",
              "place it on the {}"),
    "nav": ("navigate to the {}", "go to the {}", "walk over to the {}", "find the {}"),
}


def task_slug(name: str) -> str:
    """``"tv stand"`` -> ``"tv-stand"``: Gymnasium ids cannot hold spaces."""
    return name.replace(" ", "-")


PICK_TASKS = {task_slug(n): n for n in OBJECTS}
RECEPTACLE_TASKS = {task_slug(n): n for n in RECEPTACLES}


@dataclass(frozen=True)
class Rewards:
    """Dense rewards, Habitat's ``RearrangePickReward`` / ``PlaceReward`` defaults where they exist.

    ``dist`` x the decrease of the geodesic distance to the target each step (Habitat rounds the
    difference to mm, and so do we), ``pick`` / ``place`` bonuses, ``wrong_pick`` penalty, a
    ``collision`` penalty per blocked motion (Habitat penalises contact force, at most 0.01 a
    step), ``collisions_end`` when the episode ends from excessive collisions, a per-step ``slack``
    and ``success`` on success.
    """

    dist: float = 2.0
    pick: float = 2.0
    place: float = 5.0
    wrong_pick: float = 0.5
    drop: float = 0.5
    collision: float = 0.01
    collisions_end: float = 1.0
    slack: float = -0.005
    success: float = 10.0


def home_spec(benchmark: str, task: str) -> EmbodimentSpec:
    kind = BENCHMARK_KINDS[benchmark]
    third = "stop (> 0.5 ends the episode; success is judged then)" if kind == "nav" else \
        "grasp (> 0.5 grasps the object in view within 1 m, < -0.5 releases it, in between keeps)"
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="mobile manipulation" if kind != "nav" else "navigation",
        embodiment="mobile robot with a head camera and a magic gripper",
        action_type="continuous",
        control="base velocity + grasp",
        action_dim=3,
        agent_description="a round mobile robot base with a head camera and a gripper that picks the object "
        "it faces within 1 m, in a multi-room apartment with furniture",
        actions_description=f"3-dim: forward velocity (x 0.25 m per step), angular velocity (x 20 degrees per "
        f"step, positive turns left), {third}; each in [-1, 1]",
        simulator="Miniworld home (Habitat task definitions)",
        camera="egocentric head camera, 1.2 m high, pitched 20 degrees down, 60 degree field of view",
    )


class HomeEnv(GEAEnv):
    """One HomePick / HomePlace / HomeNav task on the common interface.

    Args:
        task: the object (HomePick, e.g. ``"red-ball"``) or receptacle (HomePlace / HomeNav, e.g.
            ``"tv-stand"``), spaces written as hyphens.
        split: ``"train"`` or ``"test"``: disjoint seed ranges, each seed its own house layout.
        splits: the seed ranges (registration passes the benchmark's).
        benchmark: ``"home_pick"``, ``"home_place"`` or ``"home_nav"``.
        render_size: head-camera image size, rendered natively (default 128).
    """

    def __init__(
        self, task: str, *, benchmark: str = "home_pick", rewards: Rewards | None = None, **options: Unpack[EnvOptions]
    ):
        if benchmark not in BENCHMARK_KINDS:
            raise ValueError(f"HomeEnv serves {sorted(BENCHMARK_KINDS)}, not {benchmark!r}")
        self.kind = BENCHMARK_KINDS[benchmark]
        known = PICK_TASKS if self.kind == "pick" else RECEPTACLE_TASKS
        if task not in known:
            raise ValueError(f"unknown {benchmark} task {task!r}; known: {sorted(known)}")
        super().__init__(home_spec(benchmark, task), **options)
        self.target = known[task]  # object or receptacle name
        self.rewards = rewards or Rewards()
        self.sim = HomeSim(self.render_size)
        self.layout: HouseLayout | None = None
        self.target_index: int | None = None  # the target object's index (pick) or the held one (place)
        self.field: np.ndarray | None = None  # geodesic distance to where the task is done
        self.collisions = 0
        self.steps = 0
        self._prev_dist = 0.0

    # -- episodes -------------------------------------------------------------------------------
    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        if self.layout is None or self.layout.seed != sim_seed:
            self.layout = generate_house(sim_seed)
        rng = np.random.default_rng([sim_seed, 0x7A5C])
        for _ in range(50):
            episode = self._sample_episode(self.layout, rng)
            if episode is not None:
                break
        else:  # pragma: no cover - every generated house has reachable receptacles
            raise RuntimeError(f"seed {sim_seed}: no valid {self.kind} episode in 50 tries")
        placements, pose, held = episode
        self.sim.build(self.layout, placements, {n: True for n, r in RECEPTACLES.items() if r.openable},
                       pose, sim_seed, held=held)
        self.collisions, self.steps = 0, 0
        self._prev_dist = self.distance_to_goal()
        phrasing = PHRASINGS[self.kind][int(rng.integers(len(PHRASINGS[self.kind])))]
        return phrasing.format(self.target)

    def _sample_episode(self, layout: HouseLayout, rng: np.random.Generator
                        ) -> tuple[list[Placement], tuple[float, float, float], int | None] | None:
        names = list(layout.receptacles)
        grid = self.sim.grid if self.sim.layout is layout else None
        if grid is None:
            from gea_envs.domains.home.house import NavGrid

            grid = NavGrid(layout)
            self.sim.grid, self.sim.layout = grid, layout
        others = [k for k in OBJECTS if k != self.target]
        distractors = [others[i] for i in rng.choice(len(others), size=int(rng.integers(3, 7)), replace=False)]
        placements: list[Placement] = []
        taken: dict[str, list[tuple[float, float]]] = {n: [] for n in names}
        held = None
        if self.kind == "pick":
            rec = layout.receptacles[names[int(rng.integers(len(names)))]]
            slot = sample_slots(rec, 1, rng)
            if not slot:
                return None
            placements.append(Placement(self.target, rec.name, *slot[0], yaw=float(rng.uniform(-math.pi, math.pi))))
            taken[rec.name].append(slot[0])
            goal_cost = grid.goal_cost_point(*slot[0], ACT_DIST, rec.room)
            anchor: Rect | tuple[float, float] = slot[0]
            face = rec.rect.center
        else:
            rec = layout.receptacles[self.target]
            if self.kind == "place":
                held_kind = others[int(rng.integers(len(others)))]
                distractors = [d for d in distractors if d != held_kind]
                placements.append(Placement(held_kind, None))
                held = 0
            goal_cost = grid.goal_cost_rect(rec.rect, ACT_DIST, rec.room)
            anchor, face = rec.rect, rec.rect.center
        for kind in distractors:
            rec_name = names[int(rng.integers(len(names)))]
            slot = sample_slots(layout.receptacles[rec_name], 1, rng, taken[rec_name])
            if slot:
                placements.append(Placement(kind, rec_name, *slot[0], yaw=float(rng.uniform(-math.pi, math.pi))))
                taken[rec_name].append(slot[0])
        if not np.isfinite(goal_cost).any():  # the slot is out of reach from the free space: resample
            return None
        field = grid.distance_field(goal_cost)
        pos = grid.free_positions()
        reachable = np.isfinite(field[grid.cells[:, 0], grid.cells[:, 1]])
        if self.kind == "nav":
            near = reachable & (field[grid.cells[:, 0], grid.cells[:, 1]] > 1.0)
        else:
            if isinstance(anchor, Rect):
                d = np.array([anchor.distance(px, pz) for px, pz in pos])
            else:
                d = np.hypot(pos[:, 0] - anchor[0], pos[:, 1] - anchor[1])
            # Within 2 m in a straight line and not round a wall (the path at most 1 m longer).
            near = reachable & (d <= START_RADIUS) & (field[grid.cells[:, 0], grid.cells[:, 1]] <= START_RADIUS + 1.0)
        if not near.any():
            return None
        x, z = pos[int(rng.choice(np.flatnonzero(near)))]
        if self.kind == "nav":
            heading = float(rng.uniform(-math.pi, math.pi))
        else:
            heading = heading_to(x, z, *face) + float(rng.normal(0.0, HEADING_NOISE))
        self.field = field
        self.target_index = 0 if self.kind in ("pick", "place") else None
        return placements, (float(x), float(z), heading), held

    # -- task state -----------------------------------------------------------------------------
    def goal_point(self) -> tuple[float, float]:
        """Where the robot acts: the target object, or the nearest point of the target receptacle."""
        x, z, _ = self.sim.pose
        if self.kind == "pick":
            return self.sim.object_xz(0)
        return self.sim.receptacle(self.target).rect.nearest(x, z)

    def distance_to_goal(self) -> float:
        """Geodesic distance from the base to the target (Habitat measures the end effector's)."""
        assert self.field is not None and self.sim.grid is not None
        x, z, _ = self.sim.pose
        return self.sim.grid.lookup(self.field, x, z)

    def nav_success(self) -> bool:
        x, z, heading = self.sim.pose
        rect = self.sim.receptacle(self.target).rect
        nx, nz = rect.nearest(x, z)
        return (rect.distance(x, z) <= NAV_SUCCESS_DIST and abs(bearing(heading, x, z, nx, nz)) <= math.radians(30)
                and self.sim.line_of_sight(x, z, nx, nz))

    # -- stepping -------------------------------------------------------------------------------
    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        assert isinstance(action, np.ndarray)
        rw = self.rewards
        self.steps += 1
        forward, turn, grip = (float(a) for a in action)
        moved = self.sim.move(forward, turn)
        reward, success, failure = rw.slack, False, None
        if moved.collided:
            self.collisions += 1
            reward -= rw.collision
        if self.kind == "pick" and grip > GRASP_ON:
            picked = self.sim.grasp()
            if picked is not None:
                if picked == self.target_index:
                    reward += rw.pick + rw.success
                    success = True
                else:
                    reward -= rw.wrong_pick
                    failure = "wrong_pick"
        elif self.kind == "place" and grip < RELEASE_BELOW and self.sim.held is not None:
            where = self.sim.release()
            if where == self.target:
                reward += rw.place + rw.success
                success = True
            else:
                reward -= rw.drop if where == "floor" else 0.0  # Habitat's place drop_pen is 0
                failure = "dropped" if where == "floor" else "wrong_receptacle"
        elif self.kind == "nav" and grip > GRASP_ON:
            success = self.nav_success()
            reward += rw.success if success else 0.0
            failure = None if success else "stopped_away_from_goal"
        dist = self.distance_to_goal()
        if not (success or failure) and math.isfinite(dist) and math.isfinite(self._prev_dist):
            reward += rw.dist * round(self._prev_dist - dist, 3)
        self._prev_dist = dist
        if failure is None and not success and self.collisions > MAX_COLLISIONS:
            failure = "collisions"
            reward -= rw.collisions_end
        terminated = success or failure is not None
        info = {"collisions": self.collisions, "distance_to_goal": dist, "failure": failure,
                "held": None if self.sim.held is None else self.sim.objects[self.sim.held].kind}
        return SimStep(float(reward), terminated, False, success=success, info=info)

    def _render_sim(self) -> np.ndarray:
        return self.sim.render()

    def privileged_state(self) -> np.ndarray:
        """Base pose, the goal point relative to it, the geodesic distance and whether something is held."""
        x, z, heading = self.sim.pose
        gx, gz = self.goal_point()
        return np.array([x, z, math.cos(heading), math.sin(heading), gx - x, gz - z,
                         min(self.distance_to_goal(), 100.0), float(self.sim.held is not None)], dtype=np.float32)

    def make_expert(self) -> Any:
        from gea_envs.domains.home.expert import HomeExpert

        return HomeExpert(self)

    def close(self) -> None:
        self.sim.close()
        super().close()
