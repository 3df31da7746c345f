"""Registers every ``gea/<Benchmark>-<Task>-v0`` id with Gymnasium, from ``benchmarks.yaml``.

Registration is data: each benchmark names its entry point, and each task becomes one id whose
kwargs carry ``benchmark`` and ``task``. ``max_steps`` (where declared) becomes Gymnasium's
``TimeLimit``; otherwise the domain's own episode limit applies.
"""

from __future__ import annotations

import gymnasium as gym

from gea_envs.benchmarks import BenchmarkConfig, BenchmarksFile, load_benchmarks, suggest

NAMESPACE = "gea"


def register_benchmarks(benchmarks: BenchmarksFile | None = None) -> list[str]:
    """Register (or re-register) every task of every benchmark; return the ids."""
    benchmarks = benchmarks or load_benchmarks()
    ids = []
    for bench in benchmarks.benchmarks.values():
        for task in bench.tasks:
            env_id = bench.env_id(task)
            gym.registry.pop(env_id, None)
            gym.register(
                id=env_id,
                entry_point=bench.entry_point,
                kwargs={"benchmark": bench.key, "task": task},
                max_episode_steps=bench.max_steps,
            )
            ids.append(env_id)
    return ids


def list_benchmarks() -> list[str]:
    return list(load_benchmarks().benchmarks)


def benchmark_config(benchmark: str) -> BenchmarkConfig:
    return load_benchmarks().benchmark(benchmark)


def list_tasks(benchmark: str) -> list[str]:
    return list(benchmark_config(benchmark).tasks)


def list_splits(benchmark: str) -> list[str]:
    return list(benchmark_config(benchmark).splits)


def env_id(benchmark: str, task: str) -> str:
    return benchmark_config(benchmark).env_id(task)


def list_env_ids(benchmark: str | None = None) -> list[str]:
    keys = [benchmark] if benchmark else list_benchmarks()
    return [env_id(key, task) for key in keys for task in list_tasks(key)]


def make(id: str, **kwargs) -> gym.Env:
    """``gym.make`` for gea ids, with an error that suggests the closest registered ids."""
    if id not in gym.registry:
        known = [k for k in gym.registry if k.startswith(f"{NAMESPACE}/")]
        raise gym.error.UnregisteredEnv(f"unknown environment id {id!r}.{suggest(id, known)}")
    return gym.make(id, **kwargs)
