"""From the common interface to what Stable-Baselines3 trains on, and back.

- Observations: the RGB image as a ``Box`` (SB3 transposes it for its CNN with its own
  ``VecTransposeImage``). For multi-task training the instruction is added as a hashed
  bag-of-words vector (:func:`encode_instruction`): each lower-cased word ``w`` adds 1 to
  component ``crc32(w) % dim``. Simple, stable across processes, no vocabulary to ship.
- ``source="state"`` replaces the image by the env's privileged simulator state
  (:func:`gea_envs.privileged_state`): for *experts* that label pixel episodes where a domain has
  no scripted one. Such a policy is not an RGB baseline and is labelled as privileged.
- Actions: a text vocabulary becomes ``Discrete(n)`` (index ``i`` is the ``i``-th text action of
  the spec) and is mapped back to text; continuous actions pass through unchanged.

The same functions convert observations at training time (wrappers) and in the leaderboard
agent, so a policy sees identical inputs in both.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gea_envs import EmbodimentSpec, privileged_state, spec_of

INSTRUCTION_DIM = 64
SOURCES = ("rgb", "state")
_WORD = re.compile(r"[a-z0-9]+")


def encode_instruction(text: str, dim: int = INSTRUCTION_DIM) -> np.ndarray:
    """Hashed bag of words: float32 counts of ``crc32(word) % dim``."""
    vector = np.zeros(dim, dtype=np.float32)
    for word in _WORD.findall(text.lower()):
        vector[zlib.crc32(word.encode()) % dim] += 1.0
    return vector


@dataclass(frozen=True)
class ObservationConfig:
    """How a common observation becomes an SB3 observation (saved with the model)."""

    with_instruction: bool = False
    instruction_dim: int = INSTRUCTION_DIM
    source: str = "rgb"

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"observation source must be one of {list(SOURCES)}, got {self.source!r}")

    def space(self, env: gym.Env) -> spaces.Space:
        if self.source == "state":
            dim = privileged_state(env).shape[0]
            main: spaces.Space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        else:
            main = env.observation_space["rgb"]
        if not self.with_instruction:
            return main
        return spaces.Dict({
            self.source: main,
            "instruction": spaces.Box(0.0, np.inf, shape=(self.instruction_dim,), dtype=np.float32),
        })

    def convert(self, obs: dict[str, Any], env: gym.Env | None = None) -> Any:
        """``env`` (the gea env the observation came from) is read only for ``source="state"``."""
        if self.source == "state":
            if env is None:
                raise ValueError("a state policy needs the env handle to read its privileged state")
            main = privileged_state(env)
        else:
            main = obs["rgb"]
        if not self.with_instruction:
            return main
        return {self.source: main, "instruction": encode_instruction(obs["instruction"], self.instruction_dim)}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class SB3ObservationWrapper(gym.ObservationWrapper):
    """``{"rgb", "instruction"}`` -> the image (or state), optionally with a bag-of-words instruction."""

    def __init__(self, env: gym.Env, config: ObservationConfig):
        super().__init__(env)
        self.config = config
        self.observation_space = config.space(env)

    def observation(self, observation: dict[str, Any]) -> Any:
        return self.config.convert(observation, self.env)


class DiscreteTextActionWrapper(gym.ActionWrapper):
    """``Discrete(n)`` for SB3 -> the env's ``n`` text actions."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.text_actions = spec_of(env).text_actions
        self.action_space = spaces.Discrete(len(self.text_actions))

    def action(self, action: Any) -> str:
        return self.text_actions[int(action)]


def adapt_env(env: gym.Env, config: ObservationConfig) -> gym.Env:
    """Wrap a gea env for SB3: observation conversion, and ``Discrete`` for text actions."""
    env = SB3ObservationWrapper(env, config)
    if spec_of(env).action_type == "text":
        env = DiscreteTextActionWrapper(env)
    return env


def action_to_env(action: Any, spec: EmbodimentSpec) -> str | np.ndarray:
    """An SB3 policy output -> the env's action format."""
    if spec.action_type == "text":
        return spec.text_actions[int(action)]
    return np.asarray(action, dtype=np.float32)
