"""Registration from benchmarks.yaml, lookup errors, and Gymnasium's env checker on real ids."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest
from env_checks import strict_check_env

import gea_envs
from gea_envs.benchmarks import DEFAULT_PATH, parse_benchmarks
from gea_envs.registry import register_benchmarks

# A sample of both domains for the default run; the slow test covers every id.
CHECK_SAMPLE = [
    "gea/BabyAI-GoToRedBall-v0",
    "gea/BabyAI-OpenDoorLoc-v0",
    "gea/BabyAI-PickupDist-v0",
    "gea/MetaWorld-reach-v0",
    "gea/MetaWorld-drawer-open-v0",
]



# -- ids --------------------------------------------------------------------------------------
def test_every_task_is_registered():
    ids = gea_envs.list_env_ids()
    expected = sum(len(gea_envs.list_tasks(b)) for b in gea_envs.list_benchmarks())
    assert len(ids) == expected == len(set(ids))
    assert all(env_id in gym.registry for env_id in ids)
    assert "gea/BabyAI-GoToRedBall-v0" in ids and "gea/MetaWorld-drawer-open-v0" in ids


def test_list_env_ids_per_benchmark():
    assert len(gea_envs.list_env_ids("babyai")) == 17
    assert all(i.startswith("gea/MetaWorld-") for i in gea_envs.list_env_ids("metaworld"))


def test_list_benchmarks_tasks_and_splits():
    assert gea_envs.list_benchmarks()[:2] == ["babyai", "metaworld"]
    assert gea_envs.list_tasks("babyai")[:2] == ["GoToRedBallGrey", "GoToRedBall"]
    assert gea_envs.list_splits("metaworld") == ["train", "test"]
    assert gea_envs.env_id("metaworld", "reach") == "gea/MetaWorld-reach-v0"


def test_registered_kwargs_name_benchmark_and_task():
    spec = gym.spec("gea/MetaWorld-reach-v0")
    assert spec.kwargs == {"benchmark": "metaworld", "task": "reach", "render_size": 128,
                           "splits": {"train": [0, 2**30], "test": [2**30, 2**31]}}
    assert spec.entry_point == "gea_envs.domains.metaworld:MetaWorldEnv"


def test_max_steps_becomes_time_limit():
    assert gym.spec("gea/MetaWorld-reach-v0").max_episode_steps == 500
    assert gym.spec("gea/BabyAI-GoToRedBall-v0").max_episode_steps is None


def test_register_benchmarks_from_another_file_returns_its_ids():
    text = DEFAULT_PATH.read_text().replace("name: BabyAI", "name: BabyAIAlt")
    ids = register_benchmarks(parse_benchmarks(text, Path("alt.yaml")))
    try:
        assert "gea/BabyAIAlt-GoToRedBall-v0" in ids
        assert gym.spec("gea/BabyAIAlt-GoToRedBall-v0").kwargs["task"] == "GoToRedBall"
        assert "gea/BabyAI-GoToRedBall-v0" not in gym.registry  # the previous file's ids are gone
    finally:
        register_benchmarks()  # the packaged file again, for the other tests
    assert "gea/BabyAIAlt-GoToRedBall-v0" not in gym.registry and "gea/BabyAI-GoToRedBall-v0" in gym.registry


def test_register_benchmarks_is_idempotent():
    before = sorted(k for k in gym.registry if k.startswith("gea/"))
    assert sorted(register_benchmarks()) == sorted(gea_envs.list_env_ids())
    assert sorted(k for k in gym.registry if k.startswith("gea/")) == before


# -- lookup errors ----------------------------------------------------------------------------
def test_gym_make_typo_id_suggests_the_close_match():
    with pytest.raises(gym.error.NameNotFound, match="Did you mean: `BabyAI-GoToRedBall`"):
        gym.make("gea/BabyAI-GoToRedBal-v0")


def test_gea_make_typo_id_suggests_the_close_matches():
    message = r"unknown environment id 'gea/MetaWorld-drawer-opn-v0'\. Did you mean: 'gea/MetaWorld-drawer-open-v0'"
    with pytest.raises(gym.error.UnregisteredEnv, match=message):
        gea_envs.make("gea/MetaWorld-drawer-opn-v0")


def test_gea_make_builds_a_registered_env():
    env = gea_envs.make("gea/BabyAI-GoToObj-v0", split="test")
    try:
        assert gea_envs.spec_of(env).task == "GoToObj"
    finally:
        env.close()


def test_unknown_task_suggests_the_close_match():
    message = r"unknown task 'GoToRedBal' of benchmark 'babyai'\. Did you mean: 'GoToRedBall'"
    with pytest.raises(KeyError, match=message):
        gea_envs.env_id("babyai", "GoToRedBal")


def test_an_env_class_built_directly_needs_the_configuration_registration_passes():
    from gea_envs.domains.metaworld import MetaWorldEnv

    with pytest.raises(ValueError, match=r"MetaWorldEnv needs its benchmark's splits and render_size: .*gym.make"):
        MetaWorldEnv("drawer-open")
    with pytest.raises(ValueError, match="Meta-World task 'drawer-opne' has no instruction"):
        MetaWorldEnv("drawer-opne", splits={"train": [0, 10]}, render_size=16)


def test_every_domain_hands_the_common_options_to_the_base_class():
    """A domain's constructor declares its own arguments and collects EnvOptions (split, splits,
    render_size, ...) in **options for GEAEnv, instead of repeating them (docs/adding-a-domain.md)."""
    import importlib
    import inspect
    import typing

    from gea_envs.core import EnvOptions

    common = set(typing.get_type_hints(EnvOptions))
    checked = []
    benchmarks = gea_envs.registry.active_benchmarks().benchmarks.values()
    for entry_point in sorted({bench.entry_point for bench in benchmarks}):
        module_name, class_name = entry_point.split(":")
        try:
            env_class = getattr(importlib.import_module(module_name), class_name)
        except ImportError:  # the domain's extra is not installed here
            continue
        parameters = list(inspect.signature(env_class.__init__).parameters.values())
        assert [p.name for p in parameters[:2]] == ["self", "task"], entry_point
        assert parameters[-1].kind is inspect.Parameter.VAR_KEYWORD, entry_point
        # Its own arguments are keyword-only, so gym.make's kwargs and a positional split cannot mix them up.
        assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in parameters[2:-1]), entry_point
        assert not common & {p.name for p in parameters}, entry_point
        checked.append(entry_point)
    assert "gea_envs.domains.babyai:BabyAIEnv" in checked


def test_registration_carries_the_configuration_of_the_file():
    """Every value an env needs from the file travels in the registration's kwargs, as plain data."""
    spec = gym.spec("gea/Atari-Pong-v0")
    atari = gea_envs.benchmark_config("atari")
    assert spec.kwargs["splits"] == {name: [r.start, r.stop] for name, r in atari.splits.items()}
    assert spec.kwargs["render_size"] == atari.render_size
    assert spec.kwargs["success_return"] == atari.task("Pong").reference_score
    assert gym.spec("gea/MetaWorld-reach-v0").max_episode_steps == gea_envs.benchmark_config("metaworld").max_steps
    json.dumps(spec.kwargs)  # a spec stays serialisable


def test_another_file_registered_becomes_the_active_one_and_its_values_reach_the_env(tmp_path):
    text = DEFAULT_PATH.read_text().replace("render_size: 128          # paper: 336x336", "render_size: 24 #")
    path = tmp_path / "other.yaml"
    path.write_text(text)
    try:
        gea_envs.register_benchmarks(path)
        assert gea_envs.benchmark_config("babyai").render_size == 24
        env = gym.make("gea/BabyAI-GoToRedBall-v0")
        assert env.reset(seed=0)[0]["rgb"].shape == (24, 24, 3)
        env.close()
    finally:
        gea_envs.register_benchmarks()
    assert gea_envs.benchmark_config("babyai").render_size == 128


def test_unknown_benchmark_suggests_the_close_match():
    message = r"unknown benchmark 'babya'; known: \[.*'babyai'.*\]\. Did you mean: 'babyai'"
    with pytest.raises(KeyError, match=message):
        gea_envs.list_tasks("babya")


@pytest.mark.parametrize("env_id", ["gea/BabyAI-GoToRedBall-v0", "gea/MetaWorld-reach-v0"])
def test_unknown_split_lists_the_known_splits(env_id: str):
    with pytest.raises(ValueError, match=r"unknown split 'validation' for \w+; known splits: \['test', 'train'\]"):
        gym.make(env_id, split="validation")


def test_check_split_names_the_known_splits():
    message = r"unknown split 'tset' of benchmark 'babyai'; known: \['test', 'train'\]\. Did you mean: 'test'"
    with pytest.raises(KeyError, match=message):
        gea_envs.benchmark_config("babyai").check_split("tset")


# -- Gymnasium's env checker ------------------------------------------------------------------
@pytest.mark.parametrize("env_id", CHECK_SAMPLE)
def test_check_env_passes_on_sample(env_id: str):
    strict_check_env(env_id)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", gea_envs.list_env_ids())
def test_check_env_passes_on_every_id(env_id: str):
    strict_check_env(env_id)
