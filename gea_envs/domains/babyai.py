"""BabyAI (minigrid): grid-world navigation from a full top-down RGB view and the level's mission.

Tasks are the 17 levels of the paper's BabyAI breakdown table. Splits are disjoint seed ranges,
so test episodes have unseen grid states and instructions (the paper's "instructions, grid
state" generalisation). Expert: minigrid's ``BabyAIBot`` (the BabyAI paper's shortest-path bot).
"""

from __future__ import annotations

import contextlib
import io
import math
from collections import deque
from typing import Any, Unpack

import numpy as np

from gea_envs._deps import require
from gea_envs.core import EmbodimentSpec, EnvOptions, GEAEnv, SimStep, resize_rgb

gym = require("gymnasium", "babyai", "BabyAI")
require("minigrid", "babyai", "BabyAI")

# Order = minigrid's Actions enum (left, right, forward, pickup, drop, toggle, done).
TEXT_ACTIONS = ("turn left", "turn right", "move forward", "pick up", "drop", "toggle", "done")


def babyai_spec(task: str, benchmark: str = "babyai") -> EmbodimentSpec:
    return EmbodimentSpec(
        benchmark=benchmark,
        task=task,
        domain="navigation",
        embodiment="virtual grid-world agent",
        action_type="text",
        control="discrete",
        text_actions=TEXT_ACTIONS,
        agent_description="a virtual agent (the red triangle) in a 2D grid world",
        actions_description=", ".join(TEXT_ACTIONS),
        simulator="BabyAI",
        camera="top-down view of the whole grid",
    )


class BabyAIEnv(GEAEnv):
    """One BabyAI level on the common interface.

    Args:
        task: level name without prefix, e.g. ``"GoToRedBall"`` (``BabyAI-GoToRedBall-v0``).
        split: ``"train"`` or ``"test"`` (disjoint seed ranges from ``benchmarks.yaml``).
        render_size: observation size; the grid is drawn at a tile size that covers it, then resized.
        progress_reward: a dense term for RL training, added to minigrid's reward: this much per action
            by which a step shortens the shortest path to the subgoal (negative when it lengthens it;
            :meth:`privileged_state`'s "actions to go", 0 once the mission is done). It is a potential
            difference (Ng et al. 1999), the BabyAI counterpart of Habitat Pick's distance reward, so it
            does not change which policies are optimal. 0 (default): minigrid's sparse reward alone.
            Success and the leaderboard's scores do not depend on it.
    """

    def __init__(self, task: str, *, benchmark: str = "babyai", progress_reward: float = 0.0,
                 **options: Unpack[EnvOptions]):
        super().__init__(babyai_spec(task, benchmark), **options)
        self.level = gym.make(f"BabyAI-{task}-v0").unwrapped
        self.last_action: int | None = None
        self.progress_reward = float(progress_reward)
        # The grid's actions to go, searched once per grid state: the progress term's "after" is the next
        # step's "before" and the critic's privileged state of the same observation.
        self._to_go: int | None = None

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        # Level generators print "Sampling rejected: ..." while searching for a valid layout.
        with contextlib.redirect_stdout(io.StringIO()):
            obs, _ = self.level.reset(seed=sim_seed)
        self.last_action = None
        self._to_go = None
        return obs["mission"]

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        self.last_action = int(action)
        before = self._actions_to_go() if self.progress_reward else 0
        _, reward, terminated, truncated, _ = self.level.step(self.last_action)
        self._to_go = None
        # minigrid gives a positive reward only when the mission is accomplished.
        success = bool(terminated and reward > 0)
        if self.progress_reward:
            after = 0 if success else self._actions_to_go()
            reward += self.progress_reward * (before - after)
        return SimStep(float(reward), terminated, truncated, success=success)

    def _noop_sim(self) -> bool:
        # The level's own time limit (no TimeLimit wrapper): an invalid action spends a step of it.
        self.level.step_count += 1
        return self.level.step_count >= self.level.max_steps

    def _render_sim(self) -> np.ndarray:
        height, width = self.render_size
        tile = max(1, math.ceil(max(height / self.level.height, width / self.level.width)))
        frame = self.level.get_frame(highlight=False, tile_size=tile)
        return resize_rgb(frame, self.render_size)

    def make_expert(self) -> BabyAIBotExpert:
        return BabyAIBotExpert(self)

    def privileged_state(self) -> np.ndarray:
        """``[actions to go / max_steps, step / max_steps, target found, carrying]`` from the full grid.

        "Actions to go" is the length of the shortest turn/forward path to a pose that faces the current
        subgoal's object (+1 for the pick up, toggle or drop that completes it; closed doors count as
        open, keys are ignored): what a time-limited episode's return-to-go mostly depends on, for a
        critic (``gea-rl --critic-state privileged``). Agents never see it.
        """
        level = self.level
        to_go = self._actions_to_go()
        return np.array([to_go / level.max_steps, level.step_count / level.max_steps,
                         float(to_go < level.max_steps), float(level.carrying is not None)], dtype=np.float32)

    def _actions_to_go(self) -> int:
        """Shortest-path actions to the current subgoal (:meth:`privileged_state`); ``max_steps`` if none."""
        if self._to_go is None:
            level = self.level
            goal = _subgoal(level.instrs, level)
            distance = _actions_to_face(level, goal[0]) if goal is not None else None
            self._to_go = level.max_steps if distance is None else min(distance + goal[1], level.max_steps)
        return self._to_go

    def close(self) -> None:
        self.level.close()


def _positions(desc: Any) -> list[tuple[int, int]]:
    return [tuple(obj.cur_pos) for obj in desc.obj_set if obj.cur_pos is not None and obj.cur_pos[0] >= 0]


def _subgoal(instr: Any, level: Any) -> tuple[list[tuple[int, int]], int] | None:
    """(cells to face, actions after facing one) of the first unfinished clause of ``instr``; None if unknown."""
    from minigrid.envs.babyai.core.verifier import (
        AfterInstr,
        AndInstr,
        BeforeInstr,
        GoToInstr,
        OpenInstr,
        PickupInstr,
        PutNextInstr,
    )

    if isinstance(instr, BeforeInstr | AndInstr):
        return _subgoal(instr.instr_a if instr.a_done != "success" else instr.instr_b, level)
    if isinstance(instr, AfterInstr):  # "do a after you do b": b first
        return _subgoal(instr.instr_b if instr.b_done != "success" else instr.instr_a, level)
    if isinstance(instr, GoToInstr):
        return _positions(instr.desc), 0
    if isinstance(instr, OpenInstr | PickupInstr):  # then a toggle or a pick up
        return _positions(instr.desc), 1
    if isinstance(instr, PutNextInstr):
        moving = instr.desc_move.obj_set
        if not any(level.carrying is obj for obj in moving):
            return _positions(instr.desc_move), 1
        free = [(x + dx, y + dy) for x, y in _positions(instr.desc_fixed)
                for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)) if level.grid.get(x + dx, y + dy) is None]
        return free, 1
    return None


def _actions_to_face(level: Any, targets: list[tuple[int, int]]) -> int | None:
    """Breadth-first search over (x, y, direction): fewest turns and steps until the agent faces a target."""
    from minigrid.core.constants import DIR_TO_VEC

    if not targets:
        return None
    wanted = set(targets)
    width, height = level.grid.width, level.grid.height

    def free(x: int, y: int) -> bool:
        cell = level.grid.get(x, y)
        return cell is None or cell.can_overlap() or (cell.type == "door" and not cell.is_locked)

    start = (int(level.agent_pos[0]), int(level.agent_pos[1]), int(level.agent_dir))
    seen, queue = {start}, deque([(start, 0)])
    while queue:
        (x, y, d), cost = queue.popleft()
        dx, dy = DIR_TO_VEC[d]
        front = (x + dx, y + dy)
        if front in wanted:
            return cost
        moves = [(x, y, (d - 1) % 4), (x, y, (d + 1) % 4)]
        if 0 <= front[0] < width and 0 <= front[1] < height and free(*front):
            moves.append((front[0], front[1], d))
        for move in moves:
            if move not in seen:
                seen.add(move)
                queue.append((move, cost + 1))
    return None


class BabyAIBotExpert:
    """minigrid's ``BabyAIBot`` emitting text actions; rebuilt at every new episode of ``env``."""

    def __init__(self, env: BabyAIEnv):
        from minigrid.utils.baby_ai_bot import BabyAIBot

        self._bot_cls = BabyAIBot
        self.env = env
        self._episode = -1
        self._bot: Any = None

    def act(self, obs: dict[str, Any]) -> str:
        if self._episode != self.env.episode_id:
            self._bot = self._bot_cls(self.env.level)
            self._episode = self.env.episode_id
            action = self._bot.replan()
        else:
            action = self._bot.replan(self.env.last_action)
        return TEXT_ACTIONS[int(action)]
