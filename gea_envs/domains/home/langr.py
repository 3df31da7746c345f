"""``LangREnv``: LLaRP's Language Rearrangement (``gea/LangR-<dataset>-v0``) in the Miniworld home.

The agent reads a rearrangement instruction and the head-camera image and answers with one
high-level **skill** per step, as text; the env's own controllers carry it out on the robot of
``sim.py`` (the base drives along the shortest path, turns, grasps) and the next observation is
the frame after it. At most 32 skills per episode (LLaRP's ``max_episode_steps``).

Skills (the text action vocabulary, the same 44 in every episode, like LLaRP's fixed skill set):
``navigate to <receptacle>`` (10), ``pick <object>`` (20), ``place on <receptacle>`` (10),
``open <fridge|cabinet>``, ``close <fridge|cabinet>``. Which are *applicable* changes with the
scene and the state: ``pick X`` needs empty hands and an X on the receptacle the robot is at
(behind an open door, if any); ``place on R`` needs something held and the robot at R (open);
``open`` / ``close`` need the robot at that receptacle in the other state; ``navigate to`` always
applies. ``info["valid_actions"]`` lists the applicable ones at reset and each step. An
inapplicable skill changes nothing, costs ``invalid`` (0.05, LLaRP's ``invalid_ac_pen``) and is
counted in ``info["num_invalid_skills"]``. Text outside the vocabulary is the common interface's invalid
action: an ``InvalidActionError`` listing the vocabulary, or with ``invalid_action="noop"`` a
flagged no-op step.

Reward (``LangRRewards``, LLaRP's ``language_rearrangement.yaml``): 10 on success (which ends the
episode), ``5 x`` the increase of task progress (the fraction of subgoals reached so far, each
"object held" and "object on its receptacle" or "door open/closed" a subgoal), the invalid-skill
penalty and a per-step slack penalty. Datasets and what each holds out: ``langr_data.py``.

Houses: ``LangR-train`` uses the training houses (its ``split="test"`` seeds are new episodes in
them: LLaRP's in-distribution ``train`` evaluation); ``new_scenes`` and the nine evaluation
datasets use test houses only, and exist only on ``split="test"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Unpack

import numpy as np

from gea_envs.core import EmbodimentSpec, EnvOptions, GEAEnv, SeedRange, SimStep
from gea_envs.domains.home import langr_data as data
from gea_envs.domains.home.catalog import OBJECTS, RECEPTACLES
from gea_envs.domains.home.env import ACT_DIST
from gea_envs.domains.home.expert import AIM, next_waypoint, steer
from gea_envs.domains.home.house import HouseLayout, NavGrid, Rect, generate_house
from gea_envs.domains.home.sim import MAX_TURN, HomeSim, bearing, sample_slots
from gea_envs.domains.home.world import Placement

OPENABLE = tuple(n for n, r in RECEPTACLES.items() if r.openable)
SKILLS: tuple[tuple[str, str], ...] = (
    tuple(("navigate", r) for r in RECEPTACLES)
    + tuple(("pick", o) for o in OBJECTS)
    + tuple(("place", r) for r in RECEPTACLES)
    + tuple(("open", r) for r in OPENABLE)
    + tuple(("close", r) for r in OPENABLE)
)


def skill_text(verb: str, arg: str) -> str:
    return {"navigate": f"navigate to {arg}", "pick": f"pick {arg}", "place": f"place on {arg}",
            "open": f"open {arg}", "close": f"close {arg}"}[verb]


TEXT_ACTIONS = tuple(skill_text(v, a) for v, a in SKILLS)
SKILL_OF = dict(zip(TEXT_ACTIONS, SKILLS, strict=True))
MAX_CONTROLLER_STEPS = 600  # base motions one skill may take (a house is at most ~20 m across)


@dataclass(frozen=True)
class LangRRewards:
    """LLaRP's ``language_rearrangement.yaml``: ``success_reward`` 10, ``progress_reward_factor`` 5,
    ``invalid_ac_pen`` 0.05. Its ``slack_reward`` is 0.0 there; the GEA paper describes a slack
    penalty, so we use Habitat's default -0.01 (pass ``LangRRewards(slack=0.0)`` for LLaRP's)."""

    success: float = 10.0
    progress: float = 5.0
    invalid: float = 0.05
    slack: float = -0.01


@dataclass
class LangREpisode:
    """One generated episode: the scene, the instruction and its goal."""

    dataset: str
    structure: str
    instruction: str
    placements: list[Placement]
    open_state: dict[str, bool]
    pose: tuple[float, float, float]
    pairs: list[tuple[int, str]]  # object index -> the receptacle it must end on
    doors: dict[str, bool] = field(default_factory=dict)  # receptacle -> must be open (True) / closed

    @property
    def subgoals(self) -> list[tuple[Any, ...]]:
        out: list[tuple[Any, ...]] = []
        for index, rec in self.pairs:
            out += [("held", index), ("on", index, rec)]
        out += [("door", rec, state) for rec, state in self.doors.items()]
        return out


def langr_spec(dataset: str, benchmark: str = "langr") -> EmbodimentSpec:
    return EmbodimentSpec(
        benchmark=benchmark,
        task=dataset,
        domain="planning",
        embodiment="mobile robot with high-level skills",
        action_type="text",
        control="discrete",
        text_actions=TEXT_ACTIONS,
        agent_description="a mobile robot with a head camera and a gripper in a multi-room apartment, "
        "commanded with high-level skills",
        actions_description="one skill per step: navigate to <receptacle>, pick <object>, place on <receptacle>, "
        "open <fridge|cabinet>, close <fridge|cabinet>. The 44 skills are the same in every episode; which "
        "apply depends on the scene and state (pick: empty hands and the object on the receptacle the robot "
        "is at; place: holding something at an open receptacle; open/close: at it). An inapplicable skill does "
        "nothing and costs 0.05",
        simulator="Miniworld home (LangR task definitions)",
        camera="egocentric head camera, 1.2 m high, pitched 20 degrees down, 60 degree field of view",
    )


def prep(rec: str) -> str:
    return "in" if RECEPTACLES[rec].openable else "on"


class LangREnv(GEAEnv):
    """One LangR dataset on the common interface.

    Args:
        task: the dataset: ``train``, ``new_scenes`` or one of the nine evaluation datasets
            (``langr_data.EVALUATION``).
        split: ``"train"`` or ``"test"`` seed ranges; only ``train`` exists on ``"train"``.
        rewards: reward constants (default LLaRP's, with a slack penalty).
    """

    def __init__(
        self, task: str, *, benchmark: str = "langr", rewards: LangRRewards | None = None, **options: Unpack[EnvOptions]
    ):
        if task not in data.DATASETS:
            raise ValueError(f"unknown LangR dataset {task!r}; known: {list(data.DATASETS)}")
        super().__init__(langr_spec(task, benchmark), **options)
        if task != "train" and self.split != "test":
            raise ValueError(f"LangR dataset {task!r} is held out for evaluation: only split 'test' "
                             f"(unseen houses); train on LangR-train")
        if "train" not in self.splits or "test" not in self.splits:
            raise ValueError(f"LangR needs 'train' and 'test' seed ranges (train and test houses), got "
                             f"{sorted(self.splits)}")
        self.dataset = task
        self.rewards = rewards or LangRRewards()
        self.sim = HomeSim(self.render_size)
        self.layout: HouseLayout | None = None
        self.episode: LangREpisode | None = None
        self.at: str | None = None  # the receptacle the robot last navigated to
        self._achieved: list[bool] = []
        self._fields: dict[str, np.ndarray] = {}
        self.num_invalid = 0

    # -- houses -----------------------------------------------------------------------------------
    def house_seed(self, sim_seed: int) -> int:
        """The layout seed of an episode: from the training houses for ``train``, else the test houses.

        The offset within this split's seed range picks the house within the pool, so
        ``LangR-train`` on the test split reuses training houses with new episodes, and every other
        dataset draws only from the test pool.
        """
        pool: SeedRange = self.splits["train" if self.dataset == "train" else "test"]
        return pool.start + (sim_seed - self.seed_range.start) % pool.size

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        house = self.house_seed(sim_seed)
        if self.layout is None or self.layout.seed != house:
            self.layout = generate_house(house)
        if self.sim.layout is not self.layout:
            self.sim.grid, self.sim.layout = NavGrid(self.layout), self.layout
        salt = data.DATASETS.index(self.dataset)
        rng = np.random.default_rng([sim_seed, 0x1A26, salt])
        episode = None
        for _ in range(100):
            episode = sample_episode(self.dataset, self.layout, self.sim.grid, rng)
            if episode is not None:
                break
        if episode is None:  # pragma: no cover - never seen: every house has every receptacle
            raise RuntimeError(f"seed {sim_seed}: no LangR {self.dataset} episode in 100 tries")
        self.episode = episode
        self.sim.build(self.layout, episode.placements, episode.open_state, episode.pose, sim_seed)
        self.at, self._fields, self.num_invalid = None, {}, 0
        self._achieved = [False] * len(episode.subgoals)
        self._update_progress()
        return episode.instruction

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        info["valid_actions"] = self.valid_actions()  # what the first skill may be, as every step reports
        return obs, info

    # -- state and goal ------------------------------------------------------------------------------
    def goal_satisfied(self) -> bool:
        ep, sim = self.episode, self.sim
        assert ep is not None
        return (all(sim.objects[i].where == rec for i, rec in ep.pairs)
                and all(sim.open_state[r] == state for r, state in ep.doors.items()))

    def _update_progress(self) -> float:
        """Mark the subgoals reached now (once reached, they stay: LLaRP's TaskProgressMonitor)."""
        ep, sim = self.episode, self.sim
        assert ep is not None
        for k, goal in enumerate(ep.subgoals):
            if self._achieved[k]:
                continue
            if goal[0] == "held":
                self._achieved[k] = sim.objects[goal[1]].ever_held
            elif goal[0] == "on":
                self._achieved[k] = sim.objects[goal[1]].where == goal[2]
            else:
                self._achieved[k] = sim.open_state[goal[1]] == goal[2]
        return sum(self._achieved) / max(len(self._achieved), 1)

    def applicable(self, verb: str, arg: str) -> bool:
        sim = self.sim
        if verb == "navigate":
            return True
        if verb == "pick":
            return sim.held is None and self._pick_candidate(arg) is not None
        if verb == "place":
            return sim.held is not None and self.at == arg and sim.open_state.get(arg, True)
        if verb == "open":
            return self.at == arg and not sim.open_state[arg]
        return self.at == arg and sim.open_state[arg]  # close

    def valid_actions(self) -> list[str]:
        return [skill_text(v, a) for v, a in SKILLS if self.applicable(v, a)]

    def _pick_candidate(self, kind: str) -> int | None:
        """The nearest accessible object of ``kind`` on the receptacle the robot is at."""
        sim = self.sim
        if self.at is None:
            return None
        x, z, _ = sim.pose
        found = [o.index for o in sim.objects if o.kind == kind and o.where == self.at and sim.accessible(o.index)]
        return min(found, key=lambda i: math.dist((x, z), sim.object_xz(i)), default=None)

    # -- skills: the env's own controllers ------------------------------------------------------------
    def _receptacle_field(self, name: str) -> np.ndarray:
        if name not in self._fields:
            grid, rec = self.sim.grid, self.sim.receptacle(name)
            assert grid is not None
            self._fields[name] = grid.distance_field(grid.goal_cost_rect(rec.rect, ACT_DIST, rec.room))
        return self._fields[name]

    def _drive_to(self, field_: np.ndarray, target: tuple[float, float] | Rect, room: int) -> bool:
        """Drive along the shortest path until within reach of ``target`` (a point, or a receptacle's
        footprint: its nearest point from where the robot is) in its ``room``, then face it."""
        sim, grid = self.sim, self.sim.grid
        assert grid is not None and self.layout is not None
        for _ in range(MAX_CONTROLLER_STEPS):
            x, z, heading = sim.pose
            gx, gz = target.nearest(x, z) if isinstance(target, Rect) else target
            # In the room, not in a doorway: from there a jamb can hide a receptacle's nearest point.
            if (math.hypot(gx - x, gz - z) <= ACT_DIST + 0.05 and grid.lookup(field_, x, z) <= ACT_DIST + 0.15
                    and self.layout.room_of(x, z) == room and sim.line_of_sight(x, z, gx, gz)):
                error = bearing(heading, x, z, gx, gz)
                if abs(error) <= AIM:
                    return True
                sim.move(0.0, float(np.clip(error / MAX_TURN, -1, 1)))
                continue
            waypoint = next_waypoint(grid, field_, x, z) or (gx, gz)
            forward, turn = steer(bearing(heading, x, z, *waypoint), math.hypot(waypoint[0] - x, waypoint[1] - z))
            sim.move(forward, turn)
        return False

    def _execute(self, verb: str, arg: str) -> bool:
        sim = self.sim
        if verb == "navigate":
            rec = sim.receptacle(arg)
            reached = self._drive_to(self._receptacle_field(arg), rec.rect, rec.room)
            self.at = arg if reached else None
            return reached
        if verb == "pick":
            index = self._pick_candidate(arg)
            assert index is not None and sim.grid is not None
            ox, oz = sim.object_xz(index)
            rec = sim.receptacle(self.at)  # type: ignore[arg-type]
            field_ = sim.grid.distance_field(sim.grid.goal_cost_point(ox, oz, ACT_DIST, rec.room))
            return self._drive_to(field_, (ox, oz), rec.room) and sim.take(index)
        x, z, heading = sim.pose
        nx, nz = sim.receptacle(arg).rect.nearest(x, z)
        sim.move(0.0, float(np.clip(bearing(heading, x, z, nx, nz) / MAX_TURN, -1, 1)))
        if verb == "place":
            return sim.place_held_on(arg)
        sim.set_open(arg, verb == "open")
        return True

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        assert self.episode is not None
        verb, arg = SKILLS[int(action)]
        rw = self.rewards
        before = sum(self._achieved) / max(len(self._achieved), 1)
        reward = rw.slack
        invalid = not self.applicable(verb, arg)
        executed = False
        if invalid:
            self.num_invalid += 1
            reward -= rw.invalid
        else:  # a controller that cannot finish (never seen in the expert sweeps) leaves things as they got
            executed = self._execute(verb, arg)
        progress = self._update_progress()
        reward += rw.progress * (progress - before)
        success = self.goal_satisfied()
        if success:
            reward += rw.success
        info = {"skill": skill_text(verb, arg), "invalid_skill": invalid, "skill_done": executed,
                "num_invalid_skills": self.num_invalid,
                "progress": progress, "valid_actions": self.valid_actions(), "at": self.at,
                "held": None if self.sim.held is None else self.sim.objects[self.sim.held].kind}
        return SimStep(float(reward), terminated=success, truncated=False, success=success, info=info)

    def _render_sim(self) -> np.ndarray:
        return self.sim.render()

    def make_expert(self) -> LangRExpert:
        return LangRExpert(self)

    def close(self) -> None:
        self.sim.close()
        super().close()


# -- episode generation ------------------------------------------------------------------------------
def _reachable_slot(layout: HouseLayout, grid: NavGrid, rec: str, rng: np.random.Generator,
                    taken: list[tuple[float, float]]) -> tuple[float, float] | None:
    receptacle = layout.receptacles[rec]
    for slot in sample_slots(receptacle, 3, rng, taken):
        if np.isfinite(grid.goal_cost_point(*slot, ACT_DIST, receptacle.room)).any():
            return slot
    return None


def sample_episode(dataset: str, layout: HouseLayout, grid: NavGrid, rng: np.random.Generator) -> LangREpisode | None:
    """A random episode of ``dataset`` in ``layout``, or None when this draw does not work out."""
    structures = data.STRUCTURES[dataset]
    structure = structures[int(rng.integers(len(structures)))]
    names = list(layout.receptacles)
    pool = list(data.TRAIN_OBJECTS)
    n_kinds = int(rng.integers(4, 8))
    kinds = [pool[i] for i in rng.choice(len(pool), size=n_kinds, replace=False)]
    if dataset == "novel_objects":
        kinds[0] = data.NOVEL_OBJECTS[int(rng.integers(len(data.NOVEL_OBJECTS)))]
    counts = [1] * len(kinds)
    if structure == "all":
        counts[0] = int(rng.integers(2, 4))
    placements: list[Placement] = []
    taken: dict[str, list[tuple[float, float]]] = {n: [] for n in names}
    for kind, count in zip(kinds, counts, strict=True):
        for _ in range(count):
            rec = names[int(rng.integers(len(names)))]
            slot = _reachable_slot(layout, grid, rec, rng, taken[rec])
            if slot is None:
                return None
            taken[rec].append(slot)
            placements.append(Placement(kind, rec, *slot, yaw=float(rng.uniform(-math.pi, math.pi))))
    open_state = {r: bool(rng.random() < 0.4) for r in OPENABLE}
    free = grid.free_positions()
    x, z = free[int(rng.integers(len(free)))]
    pose = (float(x), float(z), float(rng.uniform(-math.pi, math.pi)))
    where = [p.receptacle for p in placements]

    def other_receptacle(index: int, exclude: tuple[str, ...] = ()) -> str:
        choices = [r for r in names if r != where[index] and r not in exclude]
        return choices[int(rng.integers(len(choices)))]

    pairs: list[tuple[int, str]] = []
    doors: dict[str, bool] = {}
    fill: dict[str, str] = {}
    if structure in ("rearrange1", "rearrange2", "rearrange3"):
        n = int(structure[-1])
        order = [int(i) for i in rng.permutation(len(kinds))[:n]]
        if dataset == "novel_objects":
            order = [0]  # the novel object (kinds[0]) is the one to move
        used: tuple[str, ...] = ()
        for k, index in enumerate(order):
            rec = other_receptacle(index, used)
            used += (rec,)
            pairs.append((index, rec))
            suffix = "" if k == 0 else str(k + 1)
            fill |= {f"obj{suffix}": placements[index].kind, f"rec{suffix}": rec, f"prep{suffix}": prep(rec)}
    elif structure in ("open", "close"):
        rec = OPENABLE[int(rng.integers(len(OPENABLE)))]
        open_state[rec] = structure == "close"  # start in the other state
        doors[rec] = structure == "open"
        fill = {"rec": rec}
    elif structure == "all":
        rec = other_receptacle(0, tuple(where[:counts[0]]))
        pairs = [(i, rec) for i in range(counts[0])]
        fill = {"obj": kinds[0], "plural": OBJECTS[kinds[0]].plural, "rec": rec, "prep": prep(rec)}
    else:  # conditional
        return _conditional(dataset, placements, open_state, pose, names, where, rng)

    template_set = _templates(dataset, structure)
    template = template_set[int(rng.integers(len(template_set)))]
    if dataset == "referring_expressions":
        descriptions = OBJECTS[fill["obj"]].descriptions
        fill["desc"] = descriptions[int(rng.integers(len(descriptions)))]
    if dataset == "spatial_relationships":
        relation = _spatial_relation(layout, fill["rec"], rng)
        if relation is None:
            return None
        fill["where"] = relation
    if dataset == "context":
        fill["ctx"] = RECEPTACLES[fill["rec"]].context[0].format(obj=fill["obj"])
    text = template.format(**fill)
    if dataset == "context":  # a sentence about a situation, not a command
        text = text[0].upper() + text[1:]
    if dataset == "irrelevant_text":
        noise = data.IRRELEVANT[int(rng.integers(len(data.IRRELEVANT)))]
        core = text[0].upper() + text[1:] + "."
        text = f"{noise} {core}" if rng.random() < 0.5 else f"{core} {noise}"
    return LangREpisode(dataset, structure, text, placements, open_state, pose, pairs, doors)


def _templates(dataset: str, structure: str) -> tuple[str, ...]:
    if dataset in ("train", "new_scenes"):
        return {"rearrange1": data.TRAIN_ONE, "rearrange2": data.TRAIN_TWO, "open": data.TRAIN_OPEN,
                "close": data.TRAIN_CLOSE}[structure]
    return data.TEMPLATES[dataset]


def _spatial_relation(layout: HouseLayout, rec: str, rng: np.random.Generator) -> str | None:
    """A relational name for ``rec`` that picks it out unambiguously, or None."""
    target = layout.receptacles[rec]
    options = []
    alone = [r for r in layout.receptacles.values() if r.room == target.room]
    if len(alone) == 1:
        options.append(data.SPATIAL_RELATIONS[1].format(room=layout.rooms[target.room].name))
    for ref in alone:  # the receptacles of the target's room
        if ref.name == rec:
            continue
        gaps = sorted((_rect_gap(ref, other), other.name) for other in alone if other is not ref)
        if gaps[0][1] == rec and (len(gaps) == 1 or gaps[1][0] - gaps[0][0] >= 0.5):  # clearly ref's nearest
            options.append(data.SPATIAL_RELATIONS[0].format(ref=ref.name))
    return options[int(rng.integers(len(options)))] if options else None


def _rect_gap(a: Any, b: Any) -> float:
    dx = max(a.rect.x0 - b.rect.x1, 0.0, b.rect.x0 - a.rect.x1)
    dz = max(a.rect.z0 - b.rect.z1, 0.0, b.rect.z0 - a.rect.z1)
    return math.hypot(dx, dz)


def _conditional(dataset: str, placements: list[Placement], open_state: dict[str, bool],
                 pose: tuple[float, float, float], names: list[str], where: list[str | None],
                 rng: np.random.Generator) -> LangREpisode | None:
    """An if / otherwise instruction whose branch depends on the initial state."""
    if rng.random() < 0.5:  # condition on where an object is
        a, b = (int(i) for i in rng.choice(len(placements), size=2, replace=False))
        holds = bool(rng.random() < 0.5)
        crec = where[a] if holds else [r for r in names if r != where[a]][int(rng.integers(len(names) - 1))]
        mover = a if holds else b
        targets = [r for r in names if r != where[mover] and r != crec]
        rec = targets[int(rng.integers(len(targets)))]
        template = data.CONDITIONAL[int(rng.integers(len(data.CONDITIONAL)))]
        text = template.format(cobj=placements[a].kind, cprep=prep(str(crec)), crec=crec, rec=rec,
                               obj=placements[b].kind)
        pairs = [(mover, rec)]
    else:  # condition on a door
        crec = OPENABLE[int(rng.integers(len(OPENABLE)))]
        index = int(rng.integers(len(placements)))
        targets = [r for r in names if r != where[index] and r not in OPENABLE]
        rec = targets[int(rng.integers(len(targets)))]
        if where[index] == crec:
            return None
        template = data.CONDITIONAL_OPEN[int(rng.integers(len(data.CONDITIONAL_OPEN)))]
        text = template.format(crec=crec, obj=placements[index].kind, prep=prep(rec), rec=rec)
        pairs = [(index, crec if open_state[crec] else rec)]
    return LangREpisode(dataset, "conditional", text, placements, open_state, pose, pairs)


# -- the expert ---------------------------------------------------------------------------------------
class LangRExpert:
    """A skill planner on the privileged state (the paper's LangR expert is an RL policy; ours plans).

    Each step: with an object in hand, take it to its goal receptacle (navigate, open the door if
    closed, place); otherwise fetch the next object not yet where it belongs (navigate to it, open
    its door if closed, pick); then set the doors the goal names. Replanned from the live state
    every step, so it recovers from any skill an agent (or a test) took before.
    """

    def __init__(self, env: LangREnv):
        self.env = env

    def act(self, obs: dict[str, Any]) -> str:
        return skill_text(*self.next_skill())

    def next_skill(self) -> tuple[str, str]:
        env, sim = self.env, self.env.sim
        ep = env.episode
        assert ep is not None
        targets = dict(ep.pairs)
        if sim.held is not None:
            rec = targets.get(sim.held, sim.objects[sim.held].where)
            if rec == "held":  # holding something the goal does not mention: put it down where we are
                rec = env.at or next(iter(RECEPTACLES))
            return self._at(rec) or (("open", rec) if not sim.open_state.get(rec, True) else ("place", rec))
        for index, rec in ep.pairs:
            source = sim.objects[index].where
            if source == rec:
                continue
            return self._at(source) or (("open", source) if not sim.open_state.get(source, True)
                                        else ("pick", sim.objects[index].kind))
        for rec, state in ep.doors.items():
            if sim.open_state[rec] != state:
                return self._at(rec) or ("open" if state else "close", rec)
        return ("navigate", next(iter(RECEPTACLES)))  # the goal holds already (the episode has ended)

    def _at(self, rec: str) -> tuple[str, str] | None:
        return None if self.env.at == rec else ("navigate", rec)
