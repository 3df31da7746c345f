"""A tiny, simulator-free domain for leaderboard tests: episodes that succeed, raise, kill
their worker process, crash only once, or run slowly (for kill -9 / resume tests)."""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from gea_envs.core import EmbodimentSpec, GEAEnv, SimStep

ACTIONS = ("left", "right")
FIXTURE_YAML = """
version: 1
benchmarks:
  fixture:
    name: Fixture
    entry_point: fixture_envs:FixtureEnv
    extra: dev
    category: Test
    generalisation: seeds
    render_size: 8
    episodes: 4
    splits:
      train: [0, 1000]
      test: [1000, 2000]
    paper:
      gea: 50.0
      prior_work:
        - {score: 40.0, method: Baseline, kind: specialist, source: "a test"}
    tasks:
      fine: {paper: 50.0}
      slow: {}
      raise: {}
      crash: {}
      crash-once: {}
suites:
  tiny:
    description: the fine task
    split: test
    episodes: 3
    benchmarks:
      fixture: [fine]
"""


class FixtureEnv(GEAEnv):
    """Pick the side named in the instruction; one step per episode (five for ``slow``)."""

    def __init__(self, task: str, split: str = "train", render_size: Any = None, splits: Any = None,
                 render_mode: str | None = None, invalid_action: str = "raise", benchmark: str = "fixture"):
        spec = EmbodimentSpec(
            benchmark=benchmark, task=task, domain="test", embodiment="none", action_type="text",
            control="discrete", text_actions=ACTIONS, agent_description="a test agent",
            actions_description="left, right", simulator="none", camera="none",
        )
        super().__init__(spec, split=split, splits=splits, render_size=render_size,
                         render_mode=render_mode, invalid_action=invalid_action)  # type: ignore[arg-type]
        self.task = task
        self.target = 0
        self.t = 0

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        self.target, self.t = sim_seed % 2, 0
        return f"go {ACTIONS[self.target]}"

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        self.t += 1
        if self.task == "raise":
            raise RuntimeError("fixture env failed on purpose")
        if self.task == "crash" or (self.task == "crash-once" and self._first_time()):
            os._exit(3)  # a simulator segfault, as the parent process sees it
        if self.task == "slow":
            time.sleep(0.05)
            done = self.t >= 5
            return SimStep(float(done), terminated=done, truncated=False, success=done)
        success = int(action) == self.target
        return SimStep(float(success), terminated=True, truncated=False, success=success)

    def _first_time(self) -> bool:
        marker = Path(os.environ["FIXTURE_MARKER_DIR"]) / f"crashed-{self.sim_seed}"
        if marker.exists():
            return False
        marker.touch()
        return True

    def _render_sim(self) -> np.ndarray:
        return np.full(self.render_size + (3,), 40 * self.t % 256, dtype=np.uint8)

    def make_expert(self) -> Any:
        env = self

        class Expert:
            def act(self, obs: dict[str, Any]) -> str:
                return ACTIONS[env.target]

        return Expert()


class OtherControlFixtureEnv(FixtureEnv):
    """The fixture under another control (for the gea-collect resume check): same tasks, other action space."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.embodiment = dataclasses.replace(self.embodiment, control="discrete, mirrored")
