"""GEA Suite environments: every domain as a language-conditioned Gymnasium env.

``import gea_envs`` registers ``gea/<Benchmark>-<Task>-v0`` for every task in benchmarks.yaml.
"""

from gea_envs._deps import MissingDependencyError
from gea_envs.benchmarks import BenchmarksConfigError, load_benchmarks
from gea_envs.core import (
    EmbodimentSpec,
    ExpertUnavailableError,
    GEAEnv,
    InvalidActionError,
    SeedRange,
    TextActionSpace,
    make_expert,
    privileged_state,
    spec_of,
)
from gea_envs.registry import (
    benchmark_config,
    env_id,
    list_benchmarks,
    list_env_ids,
    list_splits,
    list_tasks,
    make,
    register_benchmarks,
)

__version__ = "0.1.0"

register_benchmarks()

__all__ = [
    "BenchmarksConfigError",
    "EmbodimentSpec",
    "ExpertUnavailableError",
    "GEAEnv",
    "InvalidActionError",
    "MissingDependencyError",
    "SeedRange",
    "TextActionSpace",
    "benchmark_config",
    "env_id",
    "list_benchmarks",
    "list_env_ids",
    "list_splits",
    "list_tasks",
    "load_benchmarks",
    "make",
    "make_expert",
    "privileged_state",
    "register_benchmarks",
    "spec_of",
]
