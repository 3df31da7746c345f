"""Shared setup for the gea_envs tests: headless rendering and env factories that clean up.

The rendering backends are chosen at import time (MuJoCo reads ``MUJOCO_GL``, pygame reads
``SDL_VIDEODRIVER``), so they are set here, before any test module imports a simulator.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from collections.abc import Callable, Iterator  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import gea_envs  # noqa: E402,F401  (registers the gea/* ids)

MakeEnv = Callable[..., gym.Env]


def _factory() -> tuple[MakeEnv, list[gym.Env]]:
    envs: list[gym.Env] = []

    def make(env_id: str, **kwargs: Any) -> gym.Env:
        kwargs.setdefault("split", "test")
        env = gym.make(env_id, **kwargs)
        envs.append(env)
        return env

    return make, envs


@pytest.fixture
def make_env() -> Iterator[MakeEnv]:
    """``make_env(id, **kwargs)``: ``gym.make`` (test split by default), closed after the test."""
    make, envs = _factory()
    yield make
    for env in envs:
        env.close()


@pytest.fixture(scope="module")
def make_module_env() -> Iterator[MakeEnv]:
    """Like ``make_env`` but shared by a module's tests (Meta-World envs take ~1 s to build)."""
    make, envs = _factory()
    yield make
    for env in envs:
        env.close()


def _run_expert(env: gym.Env, seed: int, max_steps: int | None = None) -> dict[str, Any]:
    """One expert episode from ``reset(seed=seed)``: its actions, rewards, success and first obs."""
    expert = gea_envs.make_expert(env)
    obs, info = env.reset(seed=seed)
    first_obs, sim_seed = obs, info["sim_seed"]
    actions: list[Any] = []
    rewards: list[float] = []
    success = False
    done = False
    while not done and (max_steps is None or len(actions) < max_steps):
        action = expert.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        actions.append(np.array(action, copy=True) if isinstance(action, np.ndarray) else action)
        rewards.append(float(reward))
        success = bool(info["success"])
        done = terminated or truncated
    return {"actions": actions, "rewards": rewards, "success": success, "first_obs": first_obs, "sim_seed": sim_seed}


@pytest.fixture(scope="session")
def run_expert() -> Callable[..., dict[str, Any]]:
    """``run_expert(env, seed, max_steps=None)`` -> {"actions", "rewards", "success", "first_obs", "sim_seed"}."""
    return _run_expert


# -- CI installs every extra: there, a test skipped for a missing extra is a failed install ------
def _missing_extra(report: pytest.CollectReport | pytest.TestReport) -> bool:
    return os.environ.get("CI") == "true" and report.skipped and "extra" in str(report.longrepr)


def _fail(report: pytest.CollectReport | pytest.TestReport) -> None:
    report.outcome = "failed"
    report.longrepr = f"CI=true installs every extra (make setup), but this was skipped: {report.longrepr}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Iterator[None]:
    outcome = yield
    report = outcome.get_result()
    if _missing_extra(report):
        _fail(report)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Iterator[None]:
    outcome = yield
    report = outcome.get_result()
    if _missing_extra(report):
        _fail(report)
