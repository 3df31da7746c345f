"""The common interface in gea_envs.core, without simulators: action space, specs, seeds, deps."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from gea_envs import (
    EmbodimentSpec,
    ExpertUnavailableError,
    GEAEnv,
    InvalidActionError,
    MissingDependencyError,
    SeedRange,
    TextActionSpace,
    make_expert,
    spec_of,
)
from gea_envs._deps import require
from gea_envs.core import SimStep, as_render_size, normalize_text_action

ACTIONS = ("turn left", "turn right", "move forward")


def text_spec(**overrides: Any) -> EmbodimentSpec:
    fields: dict[str, Any] = dict(
        benchmark="toy",
        task="t",
        domain="navigation",
        embodiment="dot",
        action_type="text",
        control="discrete",
        agent_description="a dot",
        actions_description=", ".join(ACTIONS),
        simulator="none",
        camera="top-down",
        text_actions=ACTIONS,
    )
    fields.update(overrides)
    return EmbodimentSpec(**fields)


class ToyEnv(GEAEnv):
    """A 1-D corridor: 'move forward' advances one cell; success at cell 3. Frame = position."""

    def __init__(self, frame_shape: tuple[int, ...] | None = None, **kwargs: Any):
        kwargs.setdefault("split", "train")
        kwargs.setdefault("splits", {"train": SeedRange(0, 10), "test": SeedRange(10, 20)})
        kwargs.setdefault("render_size", 8)
        super().__init__(text_spec(), **kwargs)
        self.frame_shape = frame_shape
        self.pos = 0

    def _reset_sim(self, sim_seed: int, options: dict[str, Any] | None) -> str:
        self.pos = 0
        return "walk three cells"

    def _step_sim(self, action: int | np.ndarray) -> SimStep:
        self.pos += int(action == ACTIONS.index("move forward"))
        return SimStep(float(self.pos >= 3), self.pos >= 3, False, success=self.pos >= 3)

    def _render_sim(self) -> np.ndarray:
        shape = self.frame_shape or self.render_size + (3,)
        return np.full(shape, self.pos, dtype=np.uint8)


# -- TextActionSpace --------------------------------------------------------------------------
def test_text_action_space_sample_is_in_vocabulary():
    space = TextActionSpace(ACTIONS, seed=0)
    samples = [space.sample() for _ in range(50)]
    assert set(samples) <= set(ACTIONS)
    assert all(space.contains(s) for s in samples)


def test_text_action_space_sample_is_deterministic_under_seed():
    a, b = TextActionSpace(ACTIONS, seed=3), TextActionSpace(ACTIONS)
    b.seed(3)
    assert [a.sample() for _ in range(20)] == [b.sample() for _ in range(20)]


def test_text_action_space_sample_varies_across_draws():
    space = TextActionSpace(ACTIONS, seed=0)
    assert len({space.sample() for _ in range(50)}) == len(ACTIONS)


def test_text_action_space_contains_normalises_case_and_whitespace():
    space = TextActionSpace(ACTIONS)
    assert space.contains("  Move Forward ")
    assert "TURN LEFT" in space
    assert not space.contains("move backward")
    assert not space.contains("moveforward")


def test_text_action_space_index_follows_declaration_order():
    space = TextActionSpace(ACTIONS)
    assert [space.index(a) for a in ACTIONS] == [0, 1, 2]
    assert space.index(" Turn Right\n") == 1


def test_text_action_space_index_of_unknown_action_lists_valid_actions():
    with pytest.raises(InvalidActionError, match=r"invalid text action 'fly'.*valid actions: \['turn left'"):
        TextActionSpace(ACTIONS).index("fly")


@pytest.mark.parametrize("action", [1, 1.0, None, b"turn left", ["turn left"], np.int64(0)])
def test_text_action_space_rejects_non_str(action: Any):
    space = TextActionSpace(ACTIONS)
    assert not space.contains(action)
    with pytest.raises(InvalidActionError, match=r"expected a text action \(str\).*valid actions"):
        space.index(action)


def test_text_action_space_sample_rejects_mask():
    with pytest.raises(NotImplementedError, match="no mask"):
        TextActionSpace(ACTIONS).sample(mask=np.ones(3, dtype=np.int8))


@pytest.mark.parametrize("actions", [(), ("go", " Go ")])
def test_text_action_space_needs_distinct_non_empty_vocabulary(actions: tuple[str, ...]):
    with pytest.raises(ValueError, match="non-empty and distinct"):
        TextActionSpace(actions)


def test_text_action_space_normalises_vocabulary_and_reports_size():
    space = TextActionSpace(["Turn Left", " drop "])
    assert space.actions == ("turn left", "drop")
    assert space.n == 2
    assert normalize_text_action("  Move Forward ") == "move forward"
    assert normalize_text_action('  Type "Kasie" ') == 'type "Kasie"'  # typed text keeps its case


def test_text_action_space_equality_and_repr():
    assert TextActionSpace(ACTIONS) == TextActionSpace([a.upper() for a in ACTIONS])
    assert TextActionSpace(ACTIONS) != TextActionSpace(ACTIONS[:2])
    assert repr(TextActionSpace(ACTIONS[:1])) == "TextActionSpace(['turn left'])"


# -- EmbodimentSpec ---------------------------------------------------------------------------
def test_embodiment_spec_round_trips_through_dict():
    spec = text_spec()
    assert EmbodimentSpec.from_dict(spec.to_dict()) == spec


def test_embodiment_spec_round_trips_with_list_text_actions():
    # JSON gives lists back; from_dict restores the tuple (and so equality and hashing).
    data = text_spec().to_dict()
    data["text_actions"] = list(data["text_actions"])
    assert EmbodimentSpec.from_dict(data) == text_spec()
    assert hash(EmbodimentSpec.from_dict(data)) == hash(text_spec())


def test_embodiment_spec_text_needs_text_actions():
    with pytest.raises(ValueError, match="toy/t: a text-action spec needs text_actions"):
        text_spec(text_actions=())


def test_embodiment_spec_continuous_needs_action_dim():
    with pytest.raises(ValueError, match="toy/t: a continuous spec needs action_dim"):
        text_spec(action_type="continuous", text_actions=())


# -- SeedRange and render sizes ---------------------------------------------------------------
def test_seed_range_maps_seed_into_range():
    rng = np.random.default_rng(0)
    split = SeedRange(100, 110)
    assert split.size == 10
    assert [split.sim_seed(s, rng) for s in (0, 9, 10, 23)] == [100, 109, 100, 103]


def test_seed_range_unseeded_draws_stay_in_range():
    rng = np.random.default_rng(0)
    split = SeedRange(100, 110)
    assert all(100 <= split.sim_seed(None, rng) < 110 for _ in range(100))


def test_seed_range_overlap():
    assert SeedRange(0, 10).overlaps(SeedRange(9, 20))
    assert not SeedRange(0, 10).overlaps(SeedRange(10, 20))
    assert not SeedRange(10, 20).overlaps(SeedRange(0, 10))


@pytest.mark.parametrize("start, stop", [(-1, 5), (5, 5), (6, 5)])
def test_seed_range_rejects_empty_or_negative(start: int, stop: int):
    with pytest.raises(ValueError, match=r"0 <= start < stop"):
        SeedRange(start, stop)


@pytest.mark.parametrize("size, expected", [(64, (64, 64)), ((48, 80), (48, 80)), ([32, 16], (32, 16))])
def test_render_size_accepts_int_or_height_width(size: Any, expected: tuple[int, int]):
    assert as_render_size(size) == expected


@pytest.mark.parametrize("size", [0, -3, (64,), (64, 64, 3), (64, 0), (64.0, 64)])
def test_render_size_rejects_bad_values(size: Any):
    with pytest.raises(ValueError, match="render_size must be a positive int or"):
        as_render_size(size)


# -- GEAEnv base behaviour (toy domain) -------------------------------------------------------
def test_gea_env_rejects_unknown_split():
    with pytest.raises(ValueError, match=r"unknown split 'dev' for toy; known splits: \['test', 'train'\]"):
        ToyEnv(split="dev")


def test_gea_env_rejects_bad_invalid_action_mode():
    with pytest.raises(ValueError, match="invalid_action must be 'raise' or 'noop', got 'ignore'"):
        ToyEnv(invalid_action="ignore")


def test_gea_env_rejects_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array', got 'human'"):
        ToyEnv(render_mode="human")


def test_gea_env_step_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        ToyEnv().step("move forward")


def test_gea_env_rejects_negative_seed():
    # GEAEnv's own check, not Gymnasium's seeding error (which would fire if the check came later).
    with pytest.raises(ValueError, match=r"^seed must be non-negative, got -1$"):
        ToyEnv().reset(seed=-1)


def test_gea_env_info_has_success_and_invalid_action():
    env = ToyEnv()
    _, info = env.reset(seed=0)
    assert info == {"success": False, "invalid_action": False, "sim_seed": 0}
    for _ in range(3):
        _, reward, terminated, _, info = env.step("move forward")
    assert (reward, terminated, info["success"], info["invalid_action"]) == (1.0, True, True, False)


def test_gea_env_wrong_frame_shape_from_domain_is_an_error():
    with pytest.raises(RuntimeError, match=r"domain rendered \(4, 4, 3\) uint8, expected \(8, 8, 3\) uint8"):
        ToyEnv(frame_shape=(4, 4, 3)).reset(seed=0)


def test_gea_env_render_without_render_mode_returns_none():
    env = ToyEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode='rgb_array'"):
        assert env.render() is None


def test_gea_env_without_expert_raises_expert_unavailable():
    with pytest.raises(ExpertUnavailableError, match="toy ships no scripted expert"):
        make_expert(ToyEnv())


def test_spec_of_and_make_expert_reject_non_gea_envs():
    env = gym.make("CartPole-v1")
    try:
        with pytest.raises(TypeError, match="spec_of needs a gea_envs env, got CartPoleEnv"):
            spec_of(env)
        with pytest.raises(TypeError, match="make_expert needs a gea_envs env, got CartPoleEnv"):
            make_expert(env)
    finally:
        env.close()


# -- optional dependencies --------------------------------------------------------------------
def test_missing_dependency_names_the_extra():
    with pytest.raises(MissingDependencyError) as err:
        require("not_a_real_module_xyz", "babyai", "BabyAI")
    message = str(err.value)
    assert "BabyAI needs the Python package 'not_a_real_module_xyz'" in message
    assert "pip install -e '.[babyai]'" in message
    assert "gea-suite[babyai]" in message


def test_missing_dependency_is_an_import_error():
    with pytest.raises(ImportError, match="needs the Python package 'not_a_real_module_xyz'"):
        require("not_a_real_module_xyz", "babyai", "BabyAI")


def test_require_returns_the_module():
    assert require("numpy", "core", "tests") is np


def test_gea_env_noop_mode_skips_the_simulator_and_flags_the_step():
    env = ToyEnv(invalid_action="noop")
    obs0, _ = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step("fly")
    assert env.pos == 0
    assert (reward, terminated, truncated, info) == (0.0, False, False, {"success": False, "invalid_action": True})
    np.testing.assert_array_equal(obs["rgb"], obs0["rgb"])


def test_gea_env_noop_steps_count_for_a_time_limit_wrapper():
    env = gym.wrappers.TimeLimit(ToyEnv(invalid_action="noop"), max_episode_steps=2)
    env.reset(seed=0)
    assert [env.step("fly")[3] for _ in range(2)] == [False, True]


def test_core_docstring_examples_run():
    import doctest

    import gea_envs.core

    result = doctest.testmod(gea_envs.core)
    assert result.attempted > 0 and result.failed == 0
