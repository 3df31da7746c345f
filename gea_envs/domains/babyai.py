"""BabyAI (minigrid): grid-world navigation from a full top-down RGB view and the level's mission.

Tasks are the 17 levels of the paper's BabyAI breakdown table. Splits are disjoint seed ranges,
so test episodes have unseen grid states and instructions (the paper's "instructions, grid
state" generalisation). Expert: minigrid's ``BabyAIBot`` (the BabyAI paper's shortest-path bot).
"""

from __future__ import annotations

import contextlib
import io
import math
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
    """

    def __init__(self, task: str, *, benchmark: str = "babyai", **options: Unpack[EnvOptions]):
        super().__init__(babyai_spec(task, benchmark), **options)
        self.level = gym.make(f"BabyAI-{task}-v0").unwrapped
        self.last_action: int | None = None

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        # Level generators print "Sampling rejected: ..." while searching for a valid layout.
        with contextlib.redirect_stdout(io.StringIO()):
            obs, _ = self.level.reset(seed=sim_seed)
        self.last_action = None
        return obs["mission"]

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        self.last_action = int(action)
        _, reward, terminated, truncated, _ = self.level.step(self.last_action)
        # minigrid gives a positive reward only when the mission is accomplished.
        return SimStep(float(reward), terminated, truncated, success=bool(terminated and reward > 0))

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

    def close(self) -> None:
        self.level.close()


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
