"""``gea-leaderboard run --invalid-action raise|noop`` with a third-party agent that emits an
invalid text action on every other step (tests/fixture_agents.py): under ``raise`` its episodes
are errors, under ``noop`` they are scored and the invalid actions are counted per episode, per
task and per agent, in the JSONL, tasks.csv, the Markdown tables and the HTML page."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from leaderboard.cli import main
from leaderboard.results import read_records

AGENT = "fixture_agents:EveryOtherInvalid"


@pytest.fixture
def fixture_benchmarks(tmp_path, monkeypatch):
    from fixture_envs import FIXTURE_YAML

    path = tmp_path / "fixture.yaml"
    path.write_text(FIXTURE_YAML)
    monkeypatch.setenv("FIXTURE_MARKER_DIR", str(tmp_path))
    return path


def run_args(benchmarks: Path, out: Path, *extra: str) -> list[str]:
    return ["--benchmarks-file", str(benchmarks), "run", "--agent", AGENT, "--benchmarks", "fixture",
            "--tasks", "fine,slow", "--episodes", "2", "--out", str(out), "--no-progress", "--video-episodes", "0",
            *extra]


def tasks_csv(out: Path) -> dict[str, dict[str, str]]:
    with (out / "tasks.csv").open() as handle:
        return {row["task"]: row for row in csv.DictReader(handle)}


def agents_rows(markdown: str) -> list[str]:
    return markdown[markdown.index("### Agents"):].split("\n\n")[1].splitlines()


def test_under_raise_an_invalid_action_makes_every_episode_an_error(fixture_benchmarks, tmp_path):
    out = tmp_path / "raise"
    assert main(run_args(fixture_benchmarks, out)) == 0  # raise is the default
    records = read_records(out / "episodes.jsonl")
    assert len(records) == 4
    for record in records:  # the first step is invalid: it raises, is retried once, then recorded
        assert record.status == "error" and record.attempts == 2 and record.invalid_actions == 0
        assert "invalid text action 'dance'" in record.error
    rows = tasks_csv(out)
    assert {t: (r["errors"], r["invalid_actions"], r["score"]) for t, r in rows.items()} == {
        "fine": ("2", "0", "0"), "slow": ("2", "0", "0")}
    assert json.loads((out / "manifest.json").read_text())["invalid_action"] == "raise"
    assert "invalid-action mode raise" in (out / "results.md").read_text()


def test_under_noop_the_episodes_are_scored_and_the_invalid_actions_counted(fixture_benchmarks, tmp_path):
    out = tmp_path / "noop"
    # Two envs in lockstep: each slot keeps its own step count.
    assert main(run_args(fixture_benchmarks, out, "--invalid-action", "noop", "--batch-size", "2")) == 0
    records = {(r.task, r.episode): r for r in read_records(out / "episodes.jsonl")}
    assert len(records) == 4
    # fine: step 1 invalid (a no-op), step 2 the named side: success, 2 steps, 1 invalid.
    # slow: succeeds after 5 simulator steps; with a no-op before each, 10 steps, 5 invalid.
    expected = {"fine": (2, 1), "slow": (10, 5)}
    for (task, _), record in records.items():
        assert record.status == "ok" and record.success and record.episode_return == 1.0
        assert (record.length, record.invalid_actions) == expected[task]
    raw = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert sorted(r["invalid_actions"] for r in raw) == [1, 1, 5, 5]

    rows = tasks_csv(out)  # per task: 2 episodes each
    assert {t: (r["errors"], r["invalid_actions"], r["score"], r["mean_length"]) for t, r in rows.items()} == {
        "fine": ("0", "2", "100", "2"), "slow": ("0", "10", "100", "10")}
    markdown = (out / "results.md").read_text()
    assert "| fine | 100.0 [100.0, 100.0] (2 invalid) | 50.0 |" in markdown
    assert "| slow | 100.0 [100.0, 100.0] (10 invalid) | – |" in markdown
    agents = agents_rows(markdown)
    assert agents[0].endswith("| IQM [95% CI] | Invalid actions |")
    assert agents[2].startswith(f"| {AGENT} | not stated | Fixture | 2 / 4 | 100.0") and agents[2].endswith("| 12 |")
    assert "invalid-action mode noop" in markdown
    page = (out / "index.html").read_text()
    assert "<th>Invalid actions</th>" in page and "<td class='num'>12</td>" in page  # the Agents table
    assert "100.0 [100.0, 100.0] (10 invalid)" in page and "<td>noop</td>" in page  # per-task table; the header's mode


def test_the_invalid_action_mode_is_part_of_the_resume_identity(fixture_benchmarks, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(run_args(fixture_benchmarks, out, "--invalid-action", "noop")) == 0
    before = (out / "episodes.jsonl").read_text()
    capsys.readouterr()
    assert main(run_args(fixture_benchmarks, out)) == 2
    assert "holds another run: invalid_action 'noop' -> 'raise'" in capsys.readouterr().err
    assert main(run_args(fixture_benchmarks, out, "--invalid-action", "noop")) == 0
    assert (out / "episodes.jsonl").read_text() == before


def test_a_manifest_from_before_the_option_resumes_as_raise(fixture_benchmarks, tmp_path, capsys):
    out = tmp_path / "old"
    assert main(run_args(fixture_benchmarks, out)) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["invalid_action"]  # what a run from before --invalid-action left
    (out / "manifest.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    assert main(run_args(fixture_benchmarks, out, "--invalid-action", "noop")) == 2
    assert "invalid_action 'raise' -> 'noop'" in capsys.readouterr().err
    assert main(run_args(fixture_benchmarks, out)) == 0
