"""Corridor: walk to the end of a one-dimensional corridor that the instruction names."""

from __future__ import annotations

from typing import Any, Unpack

import numpy as np

from gea_envs.core import EmbodimentSpec, EnvOptions, GEAEnv, SimStep

ACTIONS = ("left", "right")
LENGTHS = {"short": 3, "long": 7}  # cells; the agent starts in the middle


class CorridorEnv(GEAEnv):
    def __init__(self, task: str, *, benchmark: str = "corridor", **options: Unpack[EnvOptions]):
        spec = EmbodimentSpec(
            benchmark=benchmark, task=task, domain="corridor", embodiment="a point", action_type="text",
            control="discrete", text_actions=ACTIONS, agent_description="a point in a corridor",
            actions_description="left, right: one cell", simulator="none", camera="top-down",
        )
        super().__init__(spec, **options)
        self.length = LENGTHS[task]
        self.goal = self.position = 0

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        self.goal = (self.length - 1) * (sim_seed % 2)
        self.position = self.length // 2
        return f"go to the {ACTIONS[sim_seed % 2]} end"

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        self.position = int(np.clip(self.position + (1 if int(action) == 1 else -1), 0, self.length - 1))
        done = self.position == self.goal
        return SimStep(float(done), terminated=done, truncated=False, success=done)

    def _render_sim(self) -> np.ndarray:
        frame = np.zeros(self.render_size + (3,), dtype=np.uint8)
        width = self.render_size[1] // self.length
        frame[:, self.position * width:(self.position + 1) * width] = 255
        return frame

    def make_expert(self) -> Any:
        env = self

        class Expert:
            def act(self, obs: dict[str, Any]) -> str:
                return "right" if env.goal > env.position else "left"

        return Expert()
