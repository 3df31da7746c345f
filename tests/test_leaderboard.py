"""The leaderboard evaluator: runs, resume after kill -9, determinism, faults, Ray, reports, errors."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from leaderboard.agents import RandomAgent, UnknownAgentError, make_agent
from leaderboard.cli import main
from leaderboard.results import ResultsFileError, read_records
from leaderboard.runner import episode_seed

TESTS = Path(__file__).parent
IGNORED = {"wall_time_s", "video"}


@pytest.fixture
def fixture_benchmarks(tmp_path, monkeypatch):
    from fixture_envs import FIXTURE_YAML

    path = tmp_path / "fixture.yaml"
    path.write_text(FIXTURE_YAML)
    marker = tmp_path / "markers"
    marker.mkdir()
    monkeypatch.setenv("FIXTURE_MARKER_DIR", str(marker))
    yield path  # passed as --benchmarks-file: no process-wide setting carries it


def comparable(run_dir: Path) -> list[dict]:
    records = [
        {k: v for k, v in json.loads(r.to_json()).items() if k not in IGNORED}
        for r in read_records(run_dir / "episodes.jsonl")
    ]
    return sorted(records, key=lambda r: (r["benchmark"], r["task"], r["episode"]))


def run(*args: str) -> int:
    return main(list(args))


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke") / "expert"
    assert main(["run", "--agent", "expert", "--suite", "smoke", "--workers", "2", "--out", str(out),
                 "--no-progress"]) == 0
    return out


# -- the README's main command -----------------------------------------------------------------
def test_smoke_suite_writes_results_tables_plot_and_html(smoke_run):
    for name in ("episodes.jsonl", "manifest.json", "results.md", "results.csv", "results.tex", "scores.png",
                 "index.html", "tasks.csv"):
        assert (smoke_run / name).is_file(), name
    assert list((smoke_run / "videos").rglob("*.mp4"))


def test_smoke_table_numbers_match_a_direct_count_of_the_jsonl(smoke_run):
    lines = [json.loads(line) for line in (smoke_run / "episodes.jsonl").read_text().splitlines()]
    from gea_envs import load_benchmarks

    smoke = load_benchmarks().suite("smoke")  # e.g. 4 BabyAI, 3 Meta-World, 1 task of each Home benchmark
    assert len(lines) == sum(len(tasks) for tasks in smoke.tasks.values()) * smoke.episodes
    with (smoke_run / "results.csv").open() as handle:
        benchmarks = {row["benchmark"]: row for row in csv.DictReader(handle)}
    with (smoke_run / "tasks.csv").open() as handle:
        tasks = {(row["benchmark"], row["task"]): row for row in csv.DictReader(handle)}
    markdown = (smoke_run / "results.md").read_text()
    for key in ("babyai", "metaworld"):
        per_task: dict[str, list[bool]] = {}
        for line in lines:
            if line["benchmark"] == key:
                per_task.setdefault(line["task"], []).append(line["success"])
        expected = 100 * np.mean([np.mean(v) for v in per_task.values()])
        assert float(benchmarks[key]["score"]) == pytest.approx(expected)
        assert int(benchmarks[key]["episodes"]) == sum(len(v) for v in per_task.values())
        assert f"| {benchmarks[key]['name']} | {expected:.1f}" in markdown
        for task, successes in per_task.items():
            assert float(tasks[(key, task)]["success_rate"]) == pytest.approx(100 * np.mean(successes))


def test_manifest_records_provenance(smoke_run):
    manifest = json.loads((smoke_run / "manifest.json").read_text())
    assert manifest["agent"] == "expert" and manifest["seed"] == 0 and manifest["split"] == "test"
    assert len(manifest["benchmarks_sha256"]) == 64
    assert "gymnasium" in manifest["packages"] and manifest["command"]
    assert manifest["episodes"]["babyai"] == {"GoToRedBallNoDists": 2, "GoToRedBall": 2, "OpenDoorColor": 2,
                                              "PickupLoc": 2}


def test_table_rebuilds_the_same_report_from_results(smoke_run, capsys):
    before = (smoke_run / "results.md").read_text()
    (smoke_run / "results.md").unlink()
    assert run("table", str(smoke_run)) == 0
    assert (smoke_run / "results.md").read_text() == before


def test_html_page_renders_in_headless_chromium(smoke_run, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    assert chromium, "Chromium is needed for this test: make system-deps (Debian package 'chromium')"
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
             f"--user-data-dir={tmp_path / 'profile'}"]
    page = (smoke_run / "index.html").resolve().as_uri()
    script = ("<script>window.onload=()=>{const i=document.getElementById('plot');"
              "document.title='plot:'+i.naturalWidth+'x'+i.naturalHeight}</script>")
    probe = smoke_run / "probe.html"
    probe.write_text((smoke_run / "index.html").read_text().replace("</body>", script + "</body>"))
    dom = subprocess.run([chromium, *flags, "--virtual-time-budget=5000", "--dump-dom", probe.resolve().as_uri()],
                         capture_output=True, text=True, timeout=120).stdout
    probe.unlink()
    assert "<table" in dom and "BabyAI" in dom and "MetaWorld" in dom
    width, height = map(int, re.search(r"<title>plot:(\d+)x(\d+)</title>", dom).groups())
    assert width > 100 and height > 100, "the bar plot did not load"
    assert dom.count("class=\"video\"") >= 6, "videos of the first episode per task are linked"
    assert page


def test_compare_puts_runs_side_by_side(smoke_run, tmp_path, capsys):
    random_run = tmp_path / "random"
    assert run("run", "--agent", "random", "--benchmarks", "babyai", "--tasks", "GoToRedBall", "--episodes", "3",
               "--out", str(random_run), "--no-progress", "--video-episodes", "0") == 0
    capsys.readouterr()
    assert run("compare", str(smoke_run), str(random_run), "--out", str(tmp_path / "cmp")) == 0
    header = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| Category"))
    assert "| expert (privileged) | random |" in header  # the expert reads the simulator: marked
    assert (tmp_path / "cmp" / "index.html").is_file()
    # The agents table states each row's training budget (from the run manifests) beside mean and IQM.
    text = (tmp_path / "cmp" / "results.md").read_text()
    agents = text[text.index("### Agents"):].split("\n\n")[1].splitlines()
    assert agents[0].startswith("| Agent | Training budget | Benchmark | Tasks / episodes | Mean [95% CI] | IQM")
    assert agents[2].startswith(
        "| expert (privileged) | none (scripted, privileged simulator state) | BabyAI | 4 / 8 | 100.0")
    assert [row for row in agents if row.startswith("| random |")] == [
        next(row for row in agents if row.startswith("| random | none | BabyAI | 1 / 3 |"))]


def test_agent_training_budgets_are_read_from_their_files(tmp_path):
    from leaderboard.agents import describe_agent

    assert describe_agent("random") == "none"
    assert describe_agent("some.module:Factory") == "not stated"
    assert describe_agent(f"sb3:{tmp_path}").startswith("not stated (")  # no config.json: said, not raised


# -- reproducibility ---------------------------------------------------------------------------
def test_episode_seeds_depend_only_on_run_seed_benchmark_task_and_index():
    assert episode_seed(0, "babyai", "GoToRedBall", 3) == episode_seed(0, "babyai", "GoToRedBall", 3)
    seeds = {episode_seed(s, b, t, i) for s in (0, 1) for b in ("a", "b") for t in ("x", "y") for i in range(5)}
    assert len(seeds) == 40


@pytest.mark.parametrize("args, seed", [
    ((0, "babyai", "GoToRedBall", 0), 1069021299),
    ((0, "metaworld", "reach", 3), 361353847),
    ((7, "atari", "Breakout", 9), 197006033),
])
def test_episode_seeds_are_pinned(args, seed):
    # sha256("0/babyai/GoToRedBall/0") etc., first 4 bytes little-endian, top bit cleared. Changing
    # the derivation changes every published episode and makes old runs resume with other episodes.
    assert episode_seed(*args) == seed


def test_one_and_two_workers_give_identical_episodes(tmp_path):
    common = ["--agent", "expert", "--benchmarks", "babyai", "--tasks", "GoToRedBall,OpenDoorColor",
              "--episodes", "3", "--seed", "7", "--no-progress", "--video-episodes", "0"]
    assert run("run", *common, "--workers", "1", "--out", str(tmp_path / "w1")) == 0
    assert run("run", *common, "--workers", "2", "--batch-size", "2", "--out", str(tmp_path / "w2")) == 0
    one, two = comparable(tmp_path / "w1"), comparable(tmp_path / "w2")
    assert len(one) == 6 and one == two


def test_ray_executor_matches_local_executor(tmp_path):
    pytest.importorskip("ray", reason="the ray extra: pip install -e '.[ray]'")
    common = ["--agent", "random", "--benchmarks", "babyai", "--tasks", "GoToRedBall", "--episodes", "4",
              "--no-progress", "--video-episodes", "0", "--workers", "2"]
    assert run("run", *common, "--out", str(tmp_path / "local")) == 0
    assert run("run", *common, "--executor", "ray", "--out", str(tmp_path / "ray")) == 0
    assert comparable(tmp_path / "local") == comparable(tmp_path / "ray")


def test_resume_after_sigkill_yields_exactly_the_uninterrupted_episode_set(fixture_benchmarks, tmp_path):
    args = [sys.executable, "-m", "leaderboard", "--benchmarks-file", str(fixture_benchmarks), "run", "--agent",
            "expert", "--benchmarks", "fixture",
            "--tasks", "slow", "--episodes", "30", "--video-episodes", "0", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    killed = tmp_path / "killed"
    proc = subprocess.Popen([*args, "--out", str(killed)], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    results = killed / "episodes.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and (not results.exists() or results.read_text().count("\n") < 5):
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = results.read_text().count("\n")
    assert 5 <= done < 30, "the run must be killed part-way"
    with results.open("a") as handle:  # what a write cut by the kill leaves behind
        handle.write('{"benchmark": "fixture", "task": "sl')
    assert subprocess.run([*args, "--out", str(killed)], env=env, capture_output=True).returncode == 0
    assert subprocess.run([*args, "--out", str(tmp_path / "whole")], env=env, capture_output=True).returncode == 0
    resumed, whole = comparable(killed), comparable(tmp_path / "whole")
    assert [r["episode"] for r in resumed] == list(range(30))
    assert resumed == whole


def test_rerun_of_a_finished_run_adds_nothing(fixture_benchmarks, tmp_path):
    args = ["--benchmarks-file", str(fixture_benchmarks), "run", "--agent", "expert", "--suite", "tiny",
            "--out", str(tmp_path / "r"), "--no-progress"]
    assert run(*args) == 0
    first = (tmp_path / "r" / "episodes.jsonl").read_text()
    assert run(*args) == 0
    assert (tmp_path / "r" / "episodes.jsonl").read_text() == first


# -- faults ------------------------------------------------------------------------------------
def test_crashing_and_raising_envs_are_retried_then_recorded_as_errors(fixture_benchmarks, tmp_path):
    out = tmp_path / "faults"
    assert run("--benchmarks-file", str(fixture_benchmarks), "run", "--agent", "expert", "--benchmarks", "fixture",
               "--tasks", "fine,raise,crash,crash-once", "--episodes", "2", "--workers", "2", "--out", str(out),
               "--no-progress", "--video-episodes", "0") == 0
    records = {(r.task, r.episode): r for r in read_records(out / "episodes.jsonl")}
    assert len(records) == 8
    for task in ("raise", "crash"):
        for episode in (0, 1):
            record = records[(task, episode)]
            assert record.status == "error" and record.attempts == 2
    assert "fixture env failed on purpose" in records[("raise", 0)].error
    assert "worker process died (exit code 3)" in records[("crash", 0)].error
    for episode in (0, 1):
        assert records[("crash-once", episode)].status == "ok" and records[("crash-once", episode)].attempts == 2
        assert records[("fine", episode)].status == "ok" and records[("fine", episode)].success
    table = (out / "results.md").read_text()
    assert "(4 err)" in table  # errors are shown, and scored as failures


def test_a_chunk_queued_behind_a_crashed_episode_is_not_charged_an_attempt(fixture_benchmarks, tmp_path):
    # One worker gets its next chunk while it runs one (leaderboard.runner.PIPELINE_DEPTH): here
    # fine/0 waits in its pipe while crash/0 kills it. fine/0 never started, so it goes back to
    # the queue as it was and runs once (charged, it would run as a retry: attempts 2).
    out = tmp_path / "queued"
    assert run("--benchmarks-file", str(fixture_benchmarks), "run", "--agent", "expert", "--benchmarks", "fixture",
               "--tasks", "crash,fine", "--episodes", "1", "--workers", "1", "--out", str(out),
               "--no-progress", "--video-episodes", "0") == 0
    records = {r.task: r for r in read_records(out / "episodes.jsonl")}
    assert (records["crash"].status, records["crash"].attempts) == ("error", 2)
    assert (records["fine"].status, records["fine"].attempts) == ("ok", 1)


# -- agents ------------------------------------------------------------------------------------
def test_random_agent_is_seeded_per_episode():
    from gea_envs.domains.babyai import babyai_spec

    spec = babyai_spec("GoToRedBall")
    a, b = RandomAgent(), RandomAgent()
    a.reset(0, spec, None, seed=5)
    b.reset(3, spec, None, seed=5)
    obs = [{"rgb": None, "instruction": "x"}]
    assert [a.act(obs, [0])[0] for _ in range(10)] == [b.act(obs, [3])[0] for _ in range(10)]
    # Another episode seed, other actions (10 draws of 7 actions: equal by chance with p = 7^-10).
    a.reset(0, spec, None, seed=5)
    b.reset(3, spec, None, seed=6)
    assert [a.act(obs, [0])[0] for _ in range(10)] != [b.act(obs, [3])[0] for _ in range(10)]


def test_third_party_agent_from_module_path():
    agent = make_agent("leaderboard.agents:RandomAgent")
    assert isinstance(agent, RandomAgent)


# -- bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize("spec", ["", "nonsense", "exprt", "sb3:/no/such/dir", "no.such.module:Factory"])
def test_unknown_agent_spec_is_a_clear_error(spec):
    with pytest.raises(UnknownAgentError, match="agent"):
        make_agent(spec)


def test_cli_unknown_agent_fails_before_running(tmp_path, capsys):
    assert run("run", "--agent", "exprt", "--suite", "smoke", "--out", str(tmp_path / "x")) == 2
    err = capsys.readouterr().err
    assert "unknown agent 'exprt'" in err and "expert" in err


def test_cli_unknown_benchmark_suggests_a_close_match(tmp_path, capsys):
    assert run("run", "--agent", "random", "--benchmarks", "babyia", "--out", str(tmp_path / "x")) == 2
    err = capsys.readouterr().err
    assert "unknown benchmark 'babyia'" in err and "'babyai'" in err


def test_cli_unknown_task_and_split_are_errors(tmp_path, capsys):
    assert run("run", "--agent", "random", "--benchmarks", "babyai", "--tasks", "GoToMars",
               "--out", str(tmp_path / "x")) == 2
    assert "GoToMars" in capsys.readouterr().err
    assert run("run", "--agent", "random", "--benchmarks", "babyai", "--split", "tset",
               "--out", str(tmp_path / "x")) == 2
    assert "unknown split 'tset'" in capsys.readouterr().err


def test_cli_negative_episodes_is_rejected(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        run("run", "--agent", "random", "--suite", "smoke", "--episodes", "-1", "--out", str(tmp_path))
    assert exit_info.value.code == 2
    assert "must be a positive integer" in capsys.readouterr().err


def test_cli_unwritable_output_dir_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    assert run("run", "--agent", "random", "--suite", "smoke", "--out", str(blocker / "run")) == 2
    assert "cannot write to output directory" in capsys.readouterr().err


@pytest.mark.parametrize("option, value, named", [
    ("--agent", "random", "agent 'expert' -> 'random'"),
    ("--seed", "1", "seed 0 -> 1"),
    ("--split", "train", "split 'test' -> 'train'"),
    ("--max-steps", "3", "max_steps None -> 3"),
])
def test_cli_resume_with_different_options_is_refused(fixture_benchmarks, tmp_path, capsys, option, value, named):
    out = tmp_path / "r"
    first = {"--agent": "expert"}
    def args(options: dict[str, str]) -> list[str]:
        return ["--benchmarks-file", str(fixture_benchmarks), "run", *[x for kv in options.items() for x in kv],
                "--suite", "tiny", "--out", str(out), "--no-progress", "--video-episodes", "0"]

    assert run(*args(first)) == 0
    before = {name: (out / name).read_text() for name in ("episodes.jsonl", "manifest.json")}
    capsys.readouterr()
    assert run(*args({**first, option: value})) == 2
    err = capsys.readouterr().err
    assert "holds another run" in err and named in err and "Use a new --out" in err
    assert {name: (out / name).read_text() for name in before} == before  # nothing was run or rewritten


def test_cli_resume_with_options_that_do_not_change_episodes_is_accepted(fixture_benchmarks, tmp_path):
    common = ["--benchmarks-file", str(fixture_benchmarks), "run", "--agent", "expert", "--suite", "tiny",
              "--out", str(tmp_path / "r"), "--no-progress"]
    assert run(*common) == 0
    assert run(*common, "--workers", "2", "--batch-size", "2", "--video-episodes", "0", "--label", "x") == 0


def test_cli_resume_after_the_benchmarks_file_changed_is_refused(fixture_benchmarks, tmp_path):
    # Another process, as a user would resume: the loader caches files per path within a process.
    out = tmp_path / "r"
    args = [sys.executable, "-m", "leaderboard", "--benchmarks-file", str(fixture_benchmarks), "run", "--agent",
            "expert", "--suite", "tiny", "--out", str(out), "--no-progress", "--video-episodes", "0"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    assert subprocess.run(args, env=env, capture_output=True).returncode == 0
    fixture_benchmarks.write_text(fixture_benchmarks.read_text().replace("test: [1000, 2000]", "test: [5000, 6000]"))
    resumed = subprocess.run(args, env=env, capture_output=True, text=True)
    assert resumed.returncode == 2
    assert "holds another run: benchmarks_sha256" in resumed.stderr and str(fixture_benchmarks) in resumed.stderr


def test_error_records_are_kept_on_resume_unless_retry_errors(fixture_benchmarks, tmp_path, capsys):
    out = tmp_path / "r"
    args = ["--benchmarks-file", str(fixture_benchmarks), "run", "--agent", "expert", "--benchmarks", "fixture",
            "--tasks", "fine,raise", "--episodes", "2", "--out", str(out), "--no-progress", "--video-episodes", "0"]
    assert run(*args) == 0
    first = (out / "episodes.jsonl").read_text()
    assert [r.status for r in read_records(out / "episodes.jsonl")].count("error") == 2
    capsys.readouterr()
    assert run(*args) == 0  # resume: the errors are the result, not re-run
    assert (out / "episodes.jsonl").read_text() == first
    assert "2 recorded as errors, kept: --retry-errors re-runs them" in capsys.readouterr().err
    assert not (out / "retried-errors.jsonl").exists()

    # Mark the recorded errors, so that records written by a re-run are told apart from them.
    (out / "episodes.jsonl").write_text(first.replace("fixture env failed on purpose", "the first failure"))
    assert run(*args, "--retry-errors") == 0
    retried = read_records(out / "retried-errors.jsonl")
    assert [(r.task, r.episode) for r in retried] == [("raise", 0), ("raise", 1)]
    assert all("the first failure" in r.error for r in retried)
    records = read_records(out / "episodes.jsonl")
    assert sorted((r.task, r.episode) for r in records) == [("fine", 0), ("fine", 1), ("raise", 0), ("raise", 1)]
    errors = [r for r in records if r.status == "error"]  # the raise task failed again, in this run
    assert len(errors) == 2 and all("fixture env failed on purpose" in r.error for r in errors)


def test_malformed_results_file_names_the_line(fixture_benchmarks, tmp_path, capsys):
    out = tmp_path / "r"
    assert run("--benchmarks-file", str(fixture_benchmarks), "run", "--agent", "expert", "--suite", "tiny",
               "--out", str(out), "--no-progress") == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    lines.insert(1, "{not json")
    (out / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ResultsFileError, match=r"episodes.jsonl:2: malformed"):
        read_records(out / "episodes.jsonl")
    assert run("--benchmarks-file", str(fixture_benchmarks), "table", str(out)) == 2
    assert "episodes.jsonl:2: malformed episode record" in capsys.readouterr().err


def test_table_of_a_directory_that_is_not_a_run(tmp_path, capsys):
    assert run("table", str(tmp_path)) == 2
    assert "not a leaderboard run" in capsys.readouterr().err


def test_ls_and_validate(capsys):
    assert run("ls") == 0
    out = capsys.readouterr().out
    assert "babyai" in out and "metaworld" in out and "smoke" in out
    assert run("ls", "babyai") == 0
    assert "gea/BabyAI-GoToRedBall-v0" in capsys.readouterr().out
    assert run("validate") == 0
    assert ": ok (" in capsys.readouterr().out


def test_validate_reports_a_malformed_benchmarks_file(tmp_path, capsys, monkeypatch):
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nbenchmarks:\n  babyai:\n    name: BabyAI\n")
    assert run("--benchmarks-file", str(bad), "validate") == 2
    assert "benchmarks.babyai: missing required key" in capsys.readouterr().err


# -- how episodes end --------------------------------------------------------------------------
def test_episode_end_names_success_the_time_limit_and_the_envs_failure():
    from leaderboard.runner import episode_end

    assert episode_end(True, False, {"failure": None}) == "success"
    assert episode_end(False, True, {}) == "time_limit"
    assert episode_end(False, False, {"failure": "wrong_pick"}) == "wrong_pick"
    assert episode_end(False, False, {}) == "terminated"


def test_records_say_how_episodes_ended_and_ends_counts_them(tmp_path, capsys):
    out = tmp_path / "ends"
    # BabyAI cut at 2 steps: a random agent times out unless it succeeds at once; HomePlace: a random
    # release (grasp < -0.5 a quarter of the time) drops the held object within a few steps.
    assert run("run", "--agent", "random", "--benchmarks", "babyai", "--tasks", "GoToRedBall", "--episodes", "6",
               "--max-steps", "2", "--split", "test", "--out", str(out / "babyai"), "--no-progress",
               "--video-episodes", "0") == 0
    assert run("run", "--agent", "random", "--benchmarks", "home_place", "--tasks", "tv-stand", "--episodes", "3",
               "--max-steps", "40", "--split", "test", "--out", str(out / "home"), "--no-progress",
               "--video-episodes", "0") == 0
    babyai = read_records(out / "babyai" / "episodes.jsonl")
    assert [r.end for r in babyai] == ["success" if r.success else "time_limit" for r in babyai]
    assert any(r.end == "time_limit" for r in babyai)
    home = read_records(out / "home" / "episodes.jsonl")
    assert {r.end for r in home} <= {"success", "time_limit", "dropped", "wrong_receptacle", "collisions"}
    assert any(r.end in ("dropped", "wrong_receptacle") for r in home), [r.end for r in home]
    for r in home:  # an episode the env ended early is shorter than the limit
        assert (r.length == 40) == (r.end == "time_limit")
    capsys.readouterr()
    assert run("ends", str(out / "babyai"), str(out / "home")) == 0
    printed = capsys.readouterr().out
    n = sum(r.end == "time_limit" for r in babyai)
    assert f"- **babyai** (6 episodes): time_limit {n} ({100 * n / 6:.1f}%, 2.0 steps)" in printed
    assert "- **home_place** (3 episodes): " in printed


def test_records_from_before_the_end_field_count_as_unrecorded(tmp_path):
    from leaderboard.ends import ends_report

    line = {"benchmark": "babyai", "task": "GoToRedBall", "split": "test", "episode": 0, "seed": 1, "status": "ok",
            "success": False, "return": 0.0, "length": 64, "normalized_score": 0.0, "invalid_actions": 0,
            "wall_time_s": 0.1, "sim_seed": 1, "instruction": "go to the red ball", "attempts": 1, "error": None,
            "video": None}
    (tmp_path / "episodes.jsonl").write_text(json.dumps(line) + "\n")
    assert "unrecorded 1 (100.0%, 64.0 steps)" in ends_report(tmp_path)
