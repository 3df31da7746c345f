"""A one-step colour bandit for checking that ``gea-rl`` learns: the frame is all red or all green, one
text action pays on each. The actions are BabyAI's, so ``gea:generalist`` can act in it unchanged."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from gea_envs.core import EmbodimentSpec, GEAEnv, SimStep

BANDIT_ID = "gea-test/ColourBandit-v0"
COLOURS = {"red": (255, 0, 0), "green": (0, 255, 0)}
# gea:generalist says "pick up" on both frames (0.72 on red, 1.00 on green; session 20's model), and on red
# "turn right" 0.16, "turn left" 0.12, "done" 0.000 anywhere (so a bandit paying "done" is one PPO cannot find by
# sampling). Paying "pick up" on green and "turn right" on red, it earns green's reward and a sixth of red's (13 and
# 7 of the test seeds 1000-1019: 0.70 of it), and only a policy that reads the colour earns all of it.
PAYS = {"red": "turn right", "green": "pick up"}


class ColourBandit(GEAEnv):
    def __init__(self, spec: EmbodimentSpec, **kwargs: Any):
        super().__init__(spec, **kwargs)
        self.colour = "red"

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        self.colour = "red" if np.random.default_rng(sim_seed).random() < 0.5 else "green"
        return "go to the red ball"

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        paid = self.embodiment.text_actions[int(action)] == PAYS[self.colour]
        return SimStep(reward=float(paid), terminated=True, truncated=False, success=paid)

    def _render_sim(self) -> np.ndarray:
        frame = np.zeros((*self.render_size, 3), dtype=np.uint8)
        frame[...] = COLOURS[self.colour]
        return frame


def register_bandit(babyai_spec: EmbodimentSpec) -> str:
    spec = dataclasses.replace(babyai_spec, benchmark="colour_bandit", task="red-green")
    if BANDIT_ID not in gym.registry:
        gym.register(BANDIT_ID, entry_point=ColourBandit,
                     kwargs={"spec": spec, "splits": {"train": [0, 1000], "test": [1000, 2000]}, "render_size": 32})
    return BANDIT_ID
