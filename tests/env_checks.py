"""Shared test helper: Gymnasium's ``check_env`` with every warning turned into an error."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
from gymnasium.utils.env_checker import check_env


def strict_check_env(env: str | gym.Env, **make_kwargs: Any) -> None:
    """``check_env`` on an id (made on the test split with ``rgb_array`` rendering, then closed) or an env."""
    if not isinstance(env, str):
        _check(env)
        return
    made = gym.make(env, **{"split": "test", "render_mode": "rgb_array", **make_kwargs})
    try:
        _check(made)
    finally:
        made.close()


def _check(env: gym.Env) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
