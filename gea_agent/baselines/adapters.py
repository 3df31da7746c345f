"""From the common interface to what Stable-Baselines3 trains on, and back.

- Observations: the RGB image as a ``Box`` (SB3 transposes it for its CNN with its own
  ``VecTransposeImage``). For multi-task training the instruction is added as a hashed
  bag-of-words vector (:func:`encode_instruction`): each lower-cased word ``w`` adds 1 to
  component ``crc32(w) % dim``. Simple, stable across processes, no vocabulary to ship.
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

from gea_envs import EmbodimentSpec, spec_of

INSTRUCTION_DIM = 64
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

    def space(self, rgb_space: spaces.Box) -> spaces.Space:
        if not self.with_instruction:
            return rgb_space
        return spaces.Dict({
            "rgb": rgb_space,
            "instruction": spaces.Box(0.0, np.inf, shape=(self.instruction_dim,), dtype=np.float32),
        })

    def convert(self, obs: dict[str, Any]) -> Any:
        if not self.with_instruction:
            return obs["rgb"]
        return {"rgb": obs["rgb"], "instruction": encode_instruction(obs["instruction"], self.instruction_dim)}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class SB3ObservationWrapper(gym.ObservationWrapper):
    """``{"rgb", "instruction"}`` -> the image, or ``{"rgb", "instruction": bag-of-words}``."""

    def __init__(self, env: gym.Env, config: ObservationConfig):
        super().__init__(env)
        self.config = config
        self.observation_space = config.space(env.observation_space["rgb"])

    def observation(self, observation: dict[str, Any]) -> Any:
        return self.config.convert(observation)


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
