"""Shipped checkpoints resolve by name (``gea:tiny``), paths win over names, unknown names list the shipped ones."""

from __future__ import annotations

import pytest

from gea_agent.checkpoints import SHIPPED_DIR, UnknownCheckpointError, resolve_checkpoint, shipped_checkpoints


def test_every_shipped_directory_is_a_name():
    names = shipped_checkpoints()
    assert {"gea:tiny", "sb3:babyai-GoToRedBallNoDists-ppo", "sb3:dmc-cartpole-swingup-sac-state"} <= set(names)
    assert "__pycache__" not in " ".join(names)
    assert set(shipped_checkpoints("gea")) == {n for n in names if n.startswith("gea:")}


@pytest.mark.parametrize("arg", ["tiny", "gea-tiny", "checkpoints/gea-tiny"])
def test_names_and_the_old_repo_path_resolve_to_the_shipped_directory(arg, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the checkout: the name, not a relative path, must find it
    assert resolve_checkpoint("gea", arg) == SHIPPED_DIR / "gea-tiny"


def test_an_existing_path_wins_over_a_shipped_name(tmp_path, monkeypatch):
    (tmp_path / "tiny").mkdir()
    monkeypatch.chdir(tmp_path)
    assert resolve_checkpoint("gea", "tiny").resolve() == (tmp_path / "tiny").resolve()


def test_an_unknown_name_lists_the_shipped_checkpoints_of_its_scheme(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UnknownCheckpointError, match=r"no shipped sb3 checkpoint.*sb3:babyai-GoToRedBallNoDists-ppo"):
        resolve_checkpoint("sb3", "babyai-GoToRedBall-ppo")
    with pytest.raises(UnknownCheckpointError, match="gea:tiny") as err:
        resolve_checkpoint("gea", "huge")
    assert "sb3:" not in str(err.value)


def test_make_agent_reports_an_unknown_checkpoint_name(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3", reason="needs the baselines extra")
    from leaderboard.agents import UnknownAgentError, make_agent

    monkeypatch.chdir(tmp_path)
    with pytest.raises(UnknownAgentError, match="shipped sb3 checkpoints: .*sb3:dmc-cartpole-swingup-sac-state"):
        make_agent("sb3:nope,sample")


def test_init_provenance_names_a_shipped_checkpoint_by_its_agent_name_and_others_by_path(tmp_path):
    # A record written on one machine must not carry that machine's path to the package.
    import shutil

    from gea_agent.checkpoints import init_provenance, resolve_checkpoint

    assert init_provenance("generalist")["init"] == "gea:generalist"
    assert init_provenance(str(resolve_checkpoint("gea", "babyai")))["init"] == "gea:babyai"
    copy = tmp_path / "mine"
    shutil.copytree(resolve_checkpoint("gea", "babyai"), copy)
    assert init_provenance(str(copy))["init"] == str(copy)
