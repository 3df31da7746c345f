"""``--agent sb3:DIR``: a trained SB3 specialist acting through the leaderboard's agent protocol.

``DIR`` is a ``gea-baselines train`` directory, or the name of a checkpoint shipped in
:mod:`gea_agent.checkpoints` (``sb3:babyai-GoToRedBallNoDists-ppo``).

Observations are converted exactly as in training (:mod:`gea_agent.baselines.adapters`): the
frame is resized to the policy's ``render_size`` when the leaderboard renders at another size,
frames are stacked per slot when the policy was trained with ``frame_stack``, and actions go
back to text. The policy acts deterministically; ``sb3:DIR,sample`` samples its action
distribution instead (text actions only), seeded per episode so runs repeat — deterministic
grid-world policies tend to loop where the sampling policy they were trained as does not. A
policy trained on the privileged state (``--observation state``) reads it from the env handle
the runner passes to ``reset``, as the scripted experts do.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from gea_agent.baselines.adapters import ObservationConfig, action_to_env
from gea_agent.baselines.train import CHECKPOINT_FILE, CONFIG_FILE, MODEL_FILE, TrainConfig, algo_class
from gea_agent.checkpoints import resolve_checkpoint
from gea_envs import EmbodimentSpec
from gea_envs.core import Action, resize_rgb


class SB3Agent:
    def __init__(self, arg: str | None):
        if not arg:
            raise ValueError("the sb3 agent needs a training directory or a shipped name: --agent sb3:DIR")
        path, *options = arg.split(",")
        if any(option != "sample" for option in options):
            raise ValueError(f"unknown sb3 agent option in {arg!r}; known: sample")
        self.sample = "sample" in options
        root = resolve_checkpoint("sb3", path)
        config_path = root / CONFIG_FILE
        model_path = root / MODEL_FILE if (root / MODEL_FILE).exists() else root / CHECKPOINT_FILE
        if not config_path.is_file() or not model_path.is_file():
            raise ValueError(f"{root} is not an SB3 training directory (needs {CONFIG_FILE} and {MODEL_FILE})")
        self.config = TrainConfig(**json.loads(config_path.read_text()))
        self.observation = ObservationConfig(**self.config.observation)
        # A state policy reads the simulator through the env handle: declared (gea_api.agents.is_privileged).
        self.privileged = self.observation.source == "state"
        self.model = algo_class(self.config.algo).load(model_path, device="cpu")
        self.size = (self.config.render_size, self.config.render_size)
        if self.sample and (self.config.action_type != "text" or self.config.algo != "ppo"):
            raise ValueError("sb3:DIR,sample is for PPO policies over text actions (a Categorical to sample)")
        self._slots: dict[int, tuple[EmbodimentSpec, deque[Any] | None, gym.Env]] = {}
        self._rngs: dict[int, np.random.Generator] = {}

    def reset(self, slot: int, spec: EmbodimentSpec, env: gym.Env, seed: int) -> None:
        config = self.config
        if spec.benchmark != config.benchmark or spec.task not in config.tasks:
            raise ValueError(f"this SB3 policy was trained on {config.benchmark}/{config.tasks}, "
                             f"not {spec.benchmark}/{spec.task}")
        if spec.action_type != config.action_type or list(spec.text_actions) != config.text_actions:
            raise ValueError(f"action space of {spec.benchmark}/{spec.task} differs from the policy's")
        stack = deque(maxlen=config.frame_stack) if config.frame_stack > 1 else None
        self._slots[slot] = (spec, stack, env)
        self._rngs[slot] = np.random.default_rng(seed)

    def act(self, observations: Sequence[dict[str, Any]], slots: Sequence[int]) -> list[Action]:
        batch = [self._convert(obs, slot) for obs, slot in zip(observations, slots, strict=True)]
        if isinstance(batch[0], dict):
            stacked: Any = {k: np.stack([b[k] for b in batch]) for k in batch[0]}
        else:
            stacked = np.stack(batch)
        if self.sample:
            actions = self._sample(stacked, slots)
        else:
            actions, _ = self.model.predict(stacked, deterministic=True)
        return [action_to_env(a, self._slots[s][0]) for a, s in zip(actions, slots, strict=True)]

    def _sample(self, batch: Any, slots: Sequence[int]) -> list[int]:
        import torch

        policy = self.model.policy
        with torch.no_grad():
            probs = policy.get_distribution(policy.obs_to_tensor(batch)[0]).distribution.probs.cpu().numpy()
        return [int(self._rngs[s].choice(len(p), p=p / p.sum())) for p, s in zip(probs, slots, strict=True)]

    def _convert(self, obs: dict[str, Any], slot: int) -> Any:
        _, stack, env = self._slots[slot]
        if self.observation.source == "rgb":
            obs = {**obs, "rgb": resize_rgb(obs["rgb"], self.size)}
        converted = self.observation.convert(obs, env)
        if stack is None:
            return converted
        # VecFrameStack's layout: zeros first, newest frame last, along the channel axis.
        if not stack:
            stack.extend(np.zeros_like(converted) for _ in range(stack.maxlen or 0))
        stack.append(converted)
        return np.concatenate(list(stack), axis=-1)
