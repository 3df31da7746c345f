"""One option syntax for every agent (``--agent NAME --agent-args k=v,...``): checked before
anything is built, the old one-string spellings resolving to the same options, the options
reaching spawned workers, recorded in the manifest and part of a run's resume identity."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gea_api.agent_args import AgentArgsError, AgentParam
from gea_api.agents import AgentRef, make_agent, resolve_agent
from leaderboard.cli import main

SIDED = "fixture_agents:Sided"


@pytest.mark.parametrize("old, name, args", [
    ("sb3:runs/ppo,sample", "sb3", "path=runs/ppo,sample=true"),
    ("sb3:babyai-GoToRedBallNoDists-ppo", "sb3", "path=babyai-GoToRedBallNoDists-ppo,sample=false"),
    ("bc:babyai,sample", "bc", "path=babyai,sample=yes"),
    ("gea:tiny,temperature=0.7", "gea", "path=tiny,temperature=0.70"),
    ("gea:tiny", "gea", "path=tiny,temperature=0"),
    (f"{SIDED}=right", SIDED, "side=right"),  # module:Factory=ARG: the factory's first parameter
])
def test_the_old_spellings_resolve_to_the_same_options(old, name, args):
    assert resolve_agent(old) == resolve_agent(name, args)


def test_options_are_typed_and_defaults_left_out():
    assert resolve_agent("sb3", "path=x,sample=TRUE").args == {"path": "x", "sample": True}
    assert resolve_agent("gea", {"path": "x", "temperature": 1}).args == {"path": "x", "temperature": 1.0}
    assert resolve_agent(SIDED, "patience=3,loud=off,side=left") == AgentRef(SIDED, {"patience": 3})
    assert resolve_agent("gea:tiny,temperature=0.5").legacy_arg() == "tiny,temperature=0.5"


def test_the_spec_of_a_resolved_agent_builds_it_again():
    ref = resolve_agent(SIDED, "side=right,patience=2")
    assert ref.spec == f"{SIDED} --agent-args patience=2,side=right"
    assert resolve_agent(ref.spec) == ref
    agent = make_agent(ref.spec)
    assert (agent.side, agent.patience, agent.loud) == ("right", 2, False)


@pytest.mark.parametrize("name, args, message", [
    ("gea", "path=tiny,temprature=0.5",
     r"agent 'gea' has no option 'temprature'; valid keys: path=STR \(required\); "
     r"temperature=FLOAT \(default 0.0\)\. Did you mean: 'temperature'\?"),
    ("gea", "path=tiny,temperature=hot", r"option 'temperature' expects a number, got 'hot'"),
    ("sb3", "path=x,sample=maybe", r"option 'sample' expects true or false, got 'maybe'"),
    (SIDED, "patience=2.5", r"option 'patience' expects an integer, got '2.5'"),
    ("sb3", "sample=true", r"agent 'sb3' needs path=\.\.\. \(a gea-baselines run directory"),
    ("sb3", "path=x,sample", r"expects key=value pairs .* got 'sample' \(a flag is written sample=true\)"),
    ("sb3", "path=x,path=y", r"option 'path' is given twice"),
    ("random", "seed=1", r"agent 'random' takes no options, got 'seed'"),
    ("sb3:x", "path=y", r"option 'path' is given in 'sb3:x' and in --agent-args"),
    ("sb3:x,greedy", None, r"unknown sb3 agent option 'greedy' in 'x,greedy'; known: sample\. "
     r"The same with the option syntax: --agent sb3 --agent-args path=x,sample=true"),
    ("expert:fast", None, r"agent 'expert' takes no options, got 'fast'"),
])
def test_bad_options_are_clear_errors(name, args, message):
    with pytest.raises(AgentArgsError, match=message):
        resolve_agent(name, args)


def test_a_declared_option_list_wins_over_the_signature():
    class Declared:
        agent_args = (AgentParam("depth", int, 2),)

        def __init__(self, **options):
            self.options = options

        def reset(self, *a):
            pass

        def act(self, observations, slots):
            return []

    from gea_api import agents

    agents.register_agent("declared-test")(Declared)
    try:
        assert make_agent("declared-test", "depth=5").options == {"depth": 5}
        with pytest.raises(AgentArgsError, match=r"valid keys: depth=INT \(default 2\)"):
            resolve_agent("declared-test", "width=1")
    finally:
        agents._REGISTRY.pop("declared-test")


@pytest.fixture
def fixture_benchmarks(tmp_path, monkeypatch):
    from fixture_envs import FIXTURE_YAML

    path = tmp_path / "fixture.yaml"
    path.write_text(FIXTURE_YAML)
    monkeypatch.setenv("FIXTURE_MARKER_DIR", str(tmp_path))
    return path


def _run(benchmarks: Path, out: Path, *agent: str, episodes: int = 4) -> int:
    return main(["--benchmarks-file", str(benchmarks), "run", *agent, "--benchmarks", "fixture", "--tasks", "fine",
                 "--episodes", str(episodes), "--workers", "2", "--out", str(out), "--no-progress",
                 "--video-episodes", "0"])


def test_agent_args_reach_the_workers_and_are_the_runs_identity(fixture_benchmarks, tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(fixture_benchmarks, out, "--agent", SIDED, "--agent-args", "side=right,patience=2") == 0
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    # Sided always answers "right": an episode succeeds exactly when its instruction says right,
    # in both spawned workers (the default side, left, would give the opposite outcomes).
    assert len(records) == 4 and {r["status"] for r in records} == {"ok"}
    assert [r["success"] for r in records] == [r["instruction"] == "go right" for r in records]
    assert len({r["success"] for r in records}) == 2  # both sides occur, so the test can tell
    manifest = json.loads((out / "manifest.json").read_text())
    assert (manifest["agent"], manifest["agent_name"], manifest["agent_args"]) == (
        SIDED, SIDED, {"patience": 2, "side": "right"})
    assert manifest["privileged"] is False
    assert f"| {SIDED} (patience=2,side=right) |" in (out / "results.md").read_text()
    capsys.readouterr()

    # Other options: another run, refused with the difference named.
    assert _run(fixture_benchmarks, out, "--agent", SIDED, "--agent-args", "side=left,patience=2") == 2
    err = capsys.readouterr().err
    # side=left is the default, so the new run's options are patience=2 alone.
    assert "holds another run" in err and (f"agent '{SIDED} --agent-args patience=2,side=right' -> "
                                           f"'{SIDED} --agent-args patience=2'") in err
    # The same options in another order, spelled with a default and more episodes: the same run.
    assert _run(fixture_benchmarks, out, "--agent", SIDED, "--agent-args", "patience=2,loud=false,side=right",
                episodes=5) == 0
    assert "4 of 5 episodes already done" in capsys.readouterr().err
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 5


def test_an_old_manifest_resumes_under_the_new_spelling(fixture_benchmarks, tmp_path, capsys):
    """A manifest written before agent_args existed (only the spec string) has the same identity
    as the same agent spelled with --agent-args."""
    out = tmp_path / "run"
    assert _run(fixture_benchmarks, out, "--agent", f"{SIDED}=right", episodes=2) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    for key in ("agent_name", "agent_args", "privileged"):
        del manifest[key]
    (out / "manifest.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    assert _run(fixture_benchmarks, out, "--agent", SIDED, "--agent-args", "side=right", episodes=3) == 0
    assert "2 of 3 episodes already done" in capsys.readouterr().err


def test_step_accuracy_takes_the_same_options(tmp_path, capsys):
    assert main(["step-accuracy", "--agent", "gea", "--agent-args", "path=tiny,temperature=warm",
                 "--dataset", str(tmp_path / "no-such-data")]) == 2
    assert "option 'temperature' expects a number, got 'warm'" in capsys.readouterr().err  # before any data


def test_the_cli_rejects_a_bad_option_before_running(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["run", "--agent", "random", "--agent-args", "temperature=1", "--benchmarks", "babyai",
                 "--out", str(out)]) == 2
    assert "agent 'random' takes no options, got 'temperature'" in capsys.readouterr().err
    assert not (out / "episodes.jsonl").exists()


def test_privileged_agents_declare_it_and_the_report_marks_them(fixture_benchmarks, tmp_path):
    from gea_api.agents import ExpertAgent, RandomAgent, is_privileged

    assert is_privileged(ExpertAgent()) and not is_privileged(RandomAgent())
    assert not is_privileged(make_agent(SIDED))  # no attribute: not privileged
    out = tmp_path / "expert"
    assert main(["--benchmarks-file", str(fixture_benchmarks), "run", "--agent", "expert", "--suite", "tiny",
                 "--no-progress", "--video-episodes", "0", "--out", str(out)]) == 0
    assert json.loads((out / "manifest.json").read_text())["privileged"] is True
    text = (out / "results.md").read_text()
    assert "| expert (privileged) |" in text and "agent expert (privileged: reads the simulator)" in text


def test_a_state_based_sb3_policy_is_privileged_and_a_pixel_one_is_not():
    pytest.importorskip("stable_baselines3", reason="needs the baselines extra")
    from gea_api.agents import is_privileged

    assert is_privileged(make_agent("sb3", "path=dmc-cartpole-swingup-sac-state"))  # trained on privileged_state
    assert not is_privileged(make_agent("sb3", "path=babyai-GoToRedBallNoDists-ppo,sample=true"))


def test_a_one_string_factory_keeps_its_old_spelling_commas_included():
    from gea_api import agents

    class Echo:
        def __init__(self, arg):
            self.action = arg

        def reset(self, *a):
            pass

        def act(self, observations, slots):
            return [self.action for _ in slots]

    agents.register_agent("echo-test")(Echo)
    try:
        ref = resolve_agent("echo-test:go, then stop")
        assert ref == resolve_agent("echo-test", {"arg": "go, then stop"}) and ref.spec == "echo-test:go, then stop"
        assert make_agent(ref.spec).action == "go, then stop"  # what a worker builds from the spec
        assert make_agent("echo-test").action is None  # the argument may be left out, as before
    finally:
        agents._REGISTRY.pop("echo-test")
