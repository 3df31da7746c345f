"""Benchmarks from other installed packages: a test-only package (tests/plugin_pkg) adds the
Corridor domain through the ``gea_suite.benchmarks`` entry-point group (entry point + YAML
fragment + domain module). It is built and installed with pip into a directory outside the
checkout, put on ``PYTHONPATH`` of a ``gea-leaderboard`` subprocess, and run with two spawned
workers, which must find the plugin themselves. A benchmark, name or suite defined twice is an
error naming both sources.

The installed-package run is marked slow (``pytest -m slow tests/test_benchmark_plugins.py``);
the merging and its errors are checked quickly with a distribution written by hand."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gea_envs.benchmarks import BenchmarksConfigError, load_benchmarks

PLUGIN = Path(__file__).resolve().parent / "plugin_pkg"
SCRIPT = Path(sys.executable).with_name("gea-leaderboard")  # a console script, as a user runs it


def _run(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory) -> tuple[dict[str, str], Path]:
    """(an environment whose PYTHONPATH holds the installed plugin, a working directory)."""
    root = tmp_path_factory.mktemp("plugin")
    src = root / "src"  # a copy: pip builds in the source tree and would leave build/ in the checkout
    shutil.copytree(PLUGIN, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    site = root / "site"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = _run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index",
                 "--target", site, src], root, env)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (site / "gea_plugin_demo" / "benchmarks.yaml").is_file()  # the fragment is package data
    work = root / "work"
    work.mkdir()
    return {**env, "PYTHONPATH": str(site)}, work


# pip build + install, then a CLI run spawning two workers: ~4 s on the idle box (30-60 s on 2 busy cores)
def test_a_plugin_domain_is_listed_and_runs_with_two_workers(plugin_env):
    env, work = plugin_env
    listed = _run([SCRIPT, "ls", "corridor"], work, env)
    assert listed.returncode == 0, listed.stderr[-3000:]
    assert "gea/Corridor-short-v0" in listed.stdout and "gea/Corridor-long-v0" in listed.stdout
    done = _run([SCRIPT, "run", "--agent", "expert", "--suite", "corridor-smoke", "--workers", "2",
                 "--video-episodes", "0", "--no-progress", "--out", "out"], work, env)
    assert done.returncode == 0, done.stderr[-3000:]
    records = [json.loads(line) for line in (work / "out" / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == 4 and {r["status"] for r in records} == {"ok"}
    # The expert walks from the middle to the named end: 1 cell in the short corridor (3 cells),
    # 3 in the long one (7 cells), and succeeds every time.
    assert {(r["task"], r["length"], r["success"]) for r in records} == {("short", 1, True), ("long", 3, True)}
    with (work / "out" / "results.csv").open() as handle:
        (row,) = [r for r in csv.DictReader(handle) if r["benchmark"] == "corridor"]
    assert float(row["score"]) == 100.0
    # The plugin's fragment is part of the run's benchmarks identity.
    manifest = json.loads((work / "out" / "manifest.json").read_text())
    assert manifest["benchmarks_sha256"] != load_benchmarks(plugins=False).sha256


def _fake_plugin(root: Path, name: str, fragment: str) -> None:
    """A distribution declaring a gea_suite.benchmarks entry point, as pip would leave it on sys.path."""
    package = root / f"{name}_pkg"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "fragment.yaml").write_text(fragment)
    info = root / f"{name}_pkg-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}-pkg\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[gea_suite.benchmarks]\n{name} = {name}_pkg:fragment.yaml\n")


BLOCK = """
version: 1
benchmarks:
  {key}:
    name: {name}
    entry_point: x:Y
    extra: dev
    category: Test
    generalisation: seeds
    render_size: 8
    episodes: 1
    splits: {{test: [0, 10]}}
    tasks: {{a: {{}}}}
"""


@pytest.mark.parametrize("plugin, key, name, message", [  # one package name each: sys.modules keeps them
    ("clashkey", "babyai", "Other", r"plugin 'clashkey' \(clashkey-pkg\): .*fragment.yaml: benchmark 'babyai' is "
                                    r"already defined by .*gea_envs/benchmarks.yaml; rename it in one of them"),
    ("clashname", "other", "BabyAI", r"benchmark 'other' has the name 'BabyAI' of 'babyai' \(.*benchmarks.yaml\): "
                                     r"ids would clash"),
])
def test_a_name_defined_twice_is_an_error_naming_both_sources(tmp_path, monkeypatch, plugin, key, name, message):
    _fake_plugin(tmp_path, plugin, BLOCK.format(key=key, name=name))
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(BenchmarksConfigError, match=message):
        load_benchmarks()


def test_a_fragment_that_is_not_in_its_package_is_a_clear_error(tmp_path, monkeypatch):
    _fake_plugin(tmp_path, "lost", BLOCK.format(key="lost", name="Lost"))
    (tmp_path / "lost_pkg" / "fragment.yaml").unlink()
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(BenchmarksConfigError, match=r"entry point lost = 'lost_pkg:fragment.yaml' of lost-pkg .*"
                                                    r"'fragment.yaml' is not in package 'lost_pkg'"):
        load_benchmarks()


def test_a_plugins_fragment_merges_and_its_suites_may_name_the_main_files_benchmarks(tmp_path, monkeypatch, capsys):
    fragment = BLOCK.format(key="extra", name="Extra") + "suites:\n  mixed:\n    description: both\n" \
        "    benchmarks:\n      babyai: [GoToRedBall]\n      extra: all\n"
    _fake_plugin(tmp_path, "extra", fragment)
    monkeypatch.syspath_prepend(str(tmp_path))
    merged = load_benchmarks()
    assert merged.plugins == ("extra",) and merged.benchmark("extra").env_id("a") == "gea/Extra-a-v0"
    assert merged.suite("mixed").tasks == {"babyai": ("GoToRedBall",), "extra": ("a",)}
    assert "plugin 'extra' (extra-pkg)" in merged.sources["extra"]
    assert set(merged.benchmarks) - set(load_benchmarks(plugins=False).benchmarks) == {"extra"}
    from leaderboard.cli import main

    assert main(["validate"]) == 0
    assert "  extra: from plugin 'extra' (extra-pkg): " in capsys.readouterr().out
