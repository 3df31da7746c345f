"""Every console script: ``--help`` runs and names defaults; a missing extra names the pip extra (#14 item 7)."""

from __future__ import annotations

import importlib
import re
import sys
import tomllib
from pathlib import Path

import pytest

from gea_envs._deps import MissingDependencyError

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"
SCRIPTS = tomllib.loads(PYPROJECT.read_text())["project"]["scripts"]

# script -> (argv whose help is checked, an option and the default its help line must name)
HELP_CHECKS = {
    "gea-leaderboard": (["run", "--help"], "--workers", "1"),
    "gea-baselines": (["train", "--help"], "--seed", "0"),
    "gea-collect": (["--help"], "--workers", "1"),
    "gea-sft": (["--help"], "--steps", r"\d+"),
    "gea-rl": (["--help"], "--updates", "100"),
    "gea-iql": (["--help"], "--updates", "1000"),
    "gea-bc": (["--help"], "--steps", "3000"),
}


def console_main(script: str):
    module, attr = SCRIPTS[script].split(":")
    return getattr(importlib.import_module(module), attr)


def test_every_console_script_has_a_help_check():
    assert set(HELP_CHECKS) == set(SCRIPTS)


@pytest.mark.parametrize("script", HELP_CHECKS)
def test_help_runs_and_names_the_defaults(script, capsys, monkeypatch):
    pytest.importorskip("torch", reason="gea-sft, gea-rl and gea-bc need the 'agent' extra")
    monkeypatch.setenv("COLUMNS", "250")  # one line per option, so the default sits on the option's line
    argv, option, default = HELP_CHECKS[script]
    with pytest.raises(SystemExit) as exit_info:
        console_main(script)(argv)
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    line = next((line for line in text.splitlines() if line.lstrip().startswith(option + " ")), None)
    assert line is not None, f"{script} --help lists no {option}:\n{text}"
    assert re.search(rf"default: {default}\b", line), f"{script} --help does not name {option}'s default: {line!r}"


def _import_without(monkeypatch, module: str, missing: str):
    monkeypatch.setitem(sys.modules, missing, None)  # `import missing` now raises ModuleNotFoundError
    monkeypatch.delitem(sys.modules, module, raising=False)  # restored after the test
    return importlib.import_module(module)


@pytest.mark.parametrize("module, missing, extra, purpose", [
    ("gea_agent.rl.train", "torch", "agent", "gea-rl"),
    ("gea_agent.bc.train", "torch", "agent", "gea-bc"),
    ("gea_agent.mllm.sft", "torch", "agent", "gea-sft"),
    ("gea_api.datasets.native", "pyarrow", "agent", "The episode dataset format"),
    ("gea_api.datasets.loader", "pyarrow", "agent", "The episode dataset format"),
    ("gea_api.datasets.external", "pyarrow", "agent", "The episode dataset format"),
])
def test_a_console_script_module_without_its_extra_names_the_extra(monkeypatch, module, missing, extra, purpose):
    with pytest.raises(MissingDependencyError, match=rf"{purpose}.* needs the Python package '{missing}'.*"
                       rf"pip install 'gea-suite\[{extra}\]'"):
        _import_without(monkeypatch, module, missing)


def test_a_module_no_extra_provides_still_raises_as_it_is(monkeypatch):
    """A missing module that no extra installs is a bug, not a missing install: it is not reworded."""
    from gea_envs._deps import extra_imports

    with pytest.raises(ModuleNotFoundError) as err, extra_imports("a test"):
        import gea_no_such_module  # noqa: F401
    assert not isinstance(err.value, MissingDependencyError)


def test_gea_baselines_without_sb3_is_one_line_naming_the_extra(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    code = console_main("gea-baselines")(["train", "--benchmark", "babyai", "--task", "GoToRedBallNoDists",
                                          "--timesteps", "8", "--out", str(tmp_path / "sb3"), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("gea-baselines: error: SB3 baselines needs the Python package 'stable_baselines3'")
    assert "gea-suite[baselines]" in err and len(err.strip().splitlines()) == 1
