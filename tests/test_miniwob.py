"""MiniWoB++ on the common interface: the UI action language, headless Chromium, DOM experts, cleanup."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from env_checks import strict_check_env

import gea_envs
from gea_envs import EmbodimentSpec, InvalidActionError, spec_of
from gea_envs.domains.miniwob import (
    Element,
    UIAction,
    UIActionGrammar,
    UIActionSpace,
    _pids_using,
    clean_instruction,
    grammar_from_spec,
    miniwob_spec,
    uncovered_patch,
)

BUTTON = "gea/MiniWoB-click-button-v0"
USAGE = 'valid forms: tap X Y, type "TEXT", press KEY, scroll up|down X Y, wait'
GRAMMAR = UIActionGrammar()

needs_chromium = pytest.mark.skipif(
    not (shutil.which("chromium") or os.path.exists("/usr/bin/chromium"))
    or not os.path.exists("/usr/bin/chromedriver"),
    reason="needs Debian chromium + chromium-driver (scripts/install-system-deps.sh) and the miniwob extra",
)
# Tasks below 95% expert success on the test split, with why (docs/miniwob.md). None measured so far.
KNOWN_EXPERT_FAILURES: dict[str, float] = {}


# -- the action language (no browser) -----------------------------------------------------------
@pytest.mark.parametrize(
    "action, message",
    [
        ("tap", "invalid action 'tap': tap takes two patch coordinates: tap X Y"),
        ("tap 3", "invalid action 'tap 3': tap takes two patch coordinates: tap X Y"),
        ("tap -1 2", "invalid action 'tap -1 2': X must be an integer in 0..49, got '-1'"),
        ("tap 3 50", "invalid action 'tap 3 50': Y must be an integer in 0..49, got '50'"),
        ("tap 1.5 2", "invalid action 'tap 1.5 2': X must be an integer in 0..49, got '1.5'"),
        ("type", "invalid action 'type': type takes quoted text: type \"TEXT\""),
        ("type hello", "invalid action 'type hello': type takes quoted text: type \"TEXT\""),
        ('type ""', "invalid action 'type \"\"': type takes non-empty text"),
        ("jump 3", "invalid action 'jump 3': unknown verb 'jump'"),
        ("", "invalid action '': empty action"),
        ("press f13", "invalid action 'press f13': press takes one key of ['enter', 'tab'"),
        ("scroll left 1 1", "invalid action 'scroll left 1 1': scroll takes a direction and a patch: "
         "scroll up|down X Y"),
        ("wait 2", "invalid action 'wait 2': wait takes no argument"),
    ],
)
def test_malformed_actions_give_exact_errors(action: str, message: str):
    with pytest.raises(InvalidActionError) as err:
        GRAMMAR.parse(action)
    assert str(err.value).startswith(message), str(err.value)
    assert str(err.value).endswith(USAGE) or "press takes" in message


def test_non_string_action_is_rejected():
    with pytest.raises(InvalidActionError, match=r"expected a text action \(str\), got int 3; valid forms: tap X Y"):
        GRAMMAR.parse(3)


@pytest.mark.parametrize(
    "text, parsed, canonical",
    [
        ("tap 12 30", UIAction("tap", 12, 30), "tap 12 30"),
        ("  TAP  0   49 ", UIAction("tap", 0, 49), "tap 0 49"),
        ('type "Hello World"', UIAction("type", text="Hello World"), 'type "Hello World"'),
        ('type "say \\"hi\\" \\\\o/"', UIAction("type", text='say "hi" \\o/'), 'type "say \\"hi\\" \\\\o/"'),
        ("press Enter", UIAction("press", key="enter"), "press enter"),
        ("scroll down 3 4", UIAction("scroll", 3, 4, direction="down"), "scroll down 3 4"),
        ("Wait", UIAction("wait"), "wait"),
    ],
)
def test_actions_parse_and_print_canonically(text: str, parsed: UIAction, canonical: str):
    assert GRAMMAR.parse(text) == parsed
    assert str(parsed) == canonical
    assert GRAMMAR.parse(canonical) == parsed


def test_grid_is_configurable():
    grammar = UIActionGrammar(grid=(10, 20))
    assert grammar.parse("tap 9 19") == UIAction("tap", 9, 19)
    with pytest.raises(InvalidActionError, match="X must be an integer in 0..9, got '10'"):
        grammar.parse("tap 10 0")
    assert grammar.patch_centre(0, 0, 100, 200) == (5.0, 5.0)
    assert grammar.patch_of(99.9, 199.9, 100, 200) == (9, 19)


def test_action_space_parses_and_samples_the_closed_vocabulary():
    space = UIActionSpace(GRAMMAR, seed=0)
    assert len(space.actions) == 50 * 50 + 2 + len(GRAMMAR.keys) + 1
    assert all(space.contains(space.sample()) for _ in range(50))
    assert space.contains('type "anything"') and not space.contains("tap 50 0") and not space.contains(7)


def test_spec_lists_the_closed_vocabulary_and_the_grammar_comes_back():
    spec = miniwob_spec("click-button", GRAMMAR)
    assert spec.action_type == "text" and spec.text_actions[0] == "tap 0 0" and spec.text_actions[-1] == "wait"
    assert 'type "TEXT"' in spec.actions_description
    assert EmbodimentSpec.from_dict(spec.to_dict()) == spec
    assert grammar_from_spec(spec) == GRAMMAR


def test_instruction_is_cleaned_to_the_observation_charset():
    assert clean_instruction("Click  \u201cOK\u201d on caf\u00e9") == "Click OK on cafe"


def _box(ref: int, left: float, top: float, width: float, height: float, order: int, parent: int = 1) -> Element:
    return Element(ref, parent, "div", "", "", "", "", left, top, width, height, False, order)


def test_tap_point_avoids_elements_painted_over_the_target():
    target = _box(2, 0, 0, 80, 42, order=1)
    popup = _box(3, 32, 0, 48, 42, order=2)  # covers the right 60% of the target
    x, y = uncovered_patch(target, [target, popup], GRAMMAR, 160, 210)
    px, py = GRAMMAR.patch_centre(x, y, 160, 210)
    assert target.contains(px, py) and not popup.contains(px, py)
    child = _box(4, 0, 0, 80, 42, order=3, parent=2)  # the target's own content does not cover it
    px, py = GRAMMAR.patch_centre(*uncovered_patch(target, [target, child], GRAMMAR, 160, 210), 160, 210)
    assert abs(px - 40) <= 1.61 and abs(py - 21) <= 2.11  # a patch at the target's centre


# -- the live env -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def button(make_module_env):
    return make_module_env(BUTTON)


@needs_chromium
def test_check_env_passes():
    for env_id in (BUTTON, "gea/MiniWoB-enter-text-v0"):
        strict_check_env(env_id)


@needs_chromium
def test_observation_has_the_screenshot_and_the_utterance(button):
    obs, info = button.reset(seed=0)
    assert obs in button.observation_space
    assert obs["rgb"].shape == (160, 160, 3) and obs["rgb"].std() > 0
    assert obs["instruction"].startswith('Click on the "') and obs["instruction"].endswith('" button.')
    assert info["sim_seed"] == gea_envs.benchmark_config("miniwob").splits["test"].start


@needs_chromium
def test_spec_and_action_space(button):
    spec = spec_of(button)
    assert (spec.benchmark, spec.task, spec.domain) == ("miniwob", "click-button", "ui control")
    assert spec.action_type == "text"
    assert isinstance(button.action_space, UIActionSpace)


@needs_chromium
def test_same_seed_same_episode_and_splits_differ(button, make_env):
    a, _ = button.reset(seed=3)
    b, _ = button.reset(seed=3)
    np.testing.assert_array_equal(a["rgb"], b["rgb"])
    assert a["instruction"] == b["instruction"]
    instructions = {button.reset(seed=s)[0]["instruction"] for s in range(6)}
    assert len(instructions) > 1
    train = make_env(BUTTON, split="train")
    assert train.reset(seed=3)[1]["sim_seed"] != button.reset(seed=3)[1]["sim_seed"]


@needs_chromium
def test_malformed_action_raises_or_is_a_noop(button, make_env):
    button.reset(seed=0)
    with pytest.raises(InvalidActionError, match="invalid action 'tap 3': tap takes two patch coordinates"):
        button.step("tap 3")
    noop = make_env(BUTTON, invalid_action="noop")
    obs0, _ = noop.reset(seed=0)
    obs1, reward, terminated, truncated, info = noop.step("click the button")
    assert info["invalid_action"] is True and (reward, terminated, truncated) == (0.0, False, False)
    np.testing.assert_array_equal(obs0["rgb"], obs1["rgb"])


@needs_chromium
def test_tapping_the_target_button_succeeds(button):
    button.reset(seed=1)
    env = button.unwrapped
    target = next(e for e in env.dom if e.tag == "button" and e.text == env.fields["target"])
    x, y = uncovered_patch(target, env.dom, env.grammar, 160, 210)
    _, reward, terminated, _, info = button.step(f"tap {x} {y}")
    assert terminated and info["success"] and reward == 1.0


@needs_chromium
@pytest.mark.parametrize("task", ["click-checkboxes", "enter-text", "login-user", "use-autocomplete", "choose-list",
                                  "click-dialog-2", "focus-text-2"])
def test_dom_expert_solves_an_episode(make_env, run_expert, task):
    env = make_env(f"gea/MiniWoB-{task}-v0")
    result = run_expert(env, seed=0)
    assert result["success"], (env.unwrapped.utterance, result["actions"])
    assert all(env.action_space.contains(a) for a in result["actions"])


@needs_chromium
def test_no_browser_process_is_left_after_close():
    env = gym.make(BUTTON, split="test")
    env.reset(seed=0)
    browser = env.unwrapped.browser
    assert _pids_using(browser.profile), "chromium should be running with the env's profile"
    driver_pid = browser.driver_pid
    env.close()
    env.close()  # closing twice is fine
    assert _pids_using(browser.profile) == []
    assert not browser.profile.exists()
    assert driver_pid is not None and not _alive(driver_pid)


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"  # a zombie is dead
    except OSError:
        return False


@needs_chromium
def test_browsers_are_closed_at_interpreter_exit():
    script = (
        "import gymnasium as gym, gea_envs\n"
        f"env = gym.make({BUTTON!r}, split='test'); env.reset(seed=0)\n"
        "print(env.unwrapped.browser.profile)\n"  # no close(): the atexit hook must clean up
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    profile = Path(out.stdout.strip().splitlines()[-1])
    assert _pids_using(profile) == [] and not profile.exists()


@pytest.mark.slow
@needs_chromium
@pytest.mark.parametrize("task", gea_envs.list_tasks("miniwob"))
def test_dom_expert_solves_every_task(make_env, run_expert, task):
    env = make_env(f"gea/MiniWoB-{task}-v0")
    episodes = 20
    rate = sum(run_expert(env, seed=s)["success"] for s in range(episodes)) / episodes
    print(f"MiniWoB {task}: expert success {rate:.2f} over {episodes} test episodes")
    assert rate >= KNOWN_EXPERT_FAILURES.get(task, 0.95), f"{task}: expert success {rate:.2f}"
