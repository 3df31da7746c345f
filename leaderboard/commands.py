"""The ``gea-leaderboard`` commands; :mod:`leaderboard.cli` parses the arguments, then calls :func:`dispatch`."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

from tqdm import tqdm

from gea_api.agents import UnknownAgentError, describe_agent, is_privileged, resolve_agent
from gea_api.provenance import provenance
from gea_envs._deps import MissingDependencyError, missing_extra
from gea_envs.benchmarks import BenchmarksConfigError, BenchmarksFile, load_benchmarks
from gea_envs.registry import active_benchmarks, register_benchmarks
from leaderboard.metrics import benchmark_scores
from leaderboard.progress import progress
from leaderboard.report import RunScores, preload_in_background, write_report
from leaderboard.results import (
    RESULTS_FILE,
    EpisodeKey,
    ResultsFileError,
    ResultsWriter,
    RunManifest,
    prepare_out_dir,
    read_records,
)
from leaderboard.runner import LocalExecutor, RayExecutor, RunConfig, execute, plan_episodes


class UsageError(ValueError):
    """A command-line request that cannot be satisfied (unknown benchmark, task, ...)."""


def _split_list(text: str | None) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()] if text else []


def select_tasks(
    args: argparse.Namespace, benchmarks: BenchmarksFile
) -> tuple[dict[str, list[str]], str, dict[str, int]]:
    """(benchmark -> tasks, split, benchmark -> episodes per task) from --suite/--benchmarks/--tasks."""
    if args.suite and args.benchmarks:
        raise UsageError("give either --suite or --benchmarks, not both")
    if args.suite:
        suite = benchmarks.suite(args.suite)
        tasks = {k: list(v) for k, v in suite.tasks.items()}
        split = args.split or suite.split
        default_episodes = suite.episodes
    elif args.benchmarks:
        tasks = {}
        for key in _split_list(args.benchmarks):
            tasks[key] = list(benchmarks.benchmark(key).tasks)
        split = args.split or "test"
        default_episodes = None
    else:
        raise UsageError("choose what to run: --suite NAME or --benchmarks a,b")
    if args.tasks:
        wanted = _split_list(args.tasks)
        for task in wanted:
            if not any(task in benchmarks.benchmark(k).tasks for k in tasks):
                raise UsageError(f"task {task!r} is in none of the chosen benchmarks {sorted(tasks)}")
        tasks = {k: [t for t in v if t in wanted] for k, v in tasks.items()}
        tasks = {k: v for k, v in tasks.items() if v}
    episodes = {k: args.episodes or default_episodes or benchmarks.benchmark(k).episodes for k in tasks}
    for key in tasks:
        benchmarks.benchmark(key).check_split(split)
    return tasks, split, episodes


def command_run(args: argparse.Namespace) -> int:
    benchmarks = load_benchmarks(args.benchmarks_file)
    tasks, split, episodes = select_tasks(args, benchmarks)
    ref = resolve_agent(args.agent, args.agent_args)
    privileged = is_privileged(ref.build())  # built once here: fail before any worker starts
    out: Path = args.out
    prepare_out_dir(out)
    manifest = RunManifest(
        agent=args.agent, seed=args.seed, split=split,
        episodes={k: {t: episodes[k] for t in v} for k, v in tasks.items()},
        benchmarks_file=str(benchmarks.path), benchmarks_sha256=benchmarks.sha256,
        **provenance(), label=args.label, max_steps=args.max_steps,
        training=describe_agent(ref), invalid_action=args.invalid_action,
        agent_name=ref.name, agent_args=ref.args, privileged=privileged,
    )
    if (out / "manifest.json").exists():
        previous = RunManifest.load(out)
        manifest.check_resumes(previous, out)
        for key, per_task in previous.episodes.items():
            for task, count in per_task.items():
                merged = manifest.episodes.setdefault(key, {})
                merged[task] = max(count, merged.get(task, 0))
        manifest.label = manifest.label or previous.label
    manifest.save(out)

    items = plan_episodes(benchmarks, tasks, split, episodes, args.seed)
    with ResultsWriter(out / RESULTS_FILE, retry_errors=args.retry_errors) as writer:
        todo = [i for i in items if EpisodeKey(i.benchmark, i.task, i.split, i.episode) not in writer.done]
        skipped = len(items) - len(todo)
        if skipped:
            kept = f" ({writer.errors} recorded as errors, kept: --retry-errors re-runs them)" if writer.errors else ""
            print(f"resuming {out}: {skipped} of {len(items)} episodes already done{kept}", file=sys.stderr)
        config = RunConfig(
            agent=ref.spec, benchmarks_file=str(benchmarks.path), max_steps=args.max_steps,
            video_dir=str(out) if args.video_episodes else None, video_episodes=args.video_episodes,
            invalid_action=args.invalid_action,
        )
        executor: LocalExecutor | RayExecutor = (
            RayExecutor(args.workers, args.ray_address) if args.executor == "ray" else LocalExecutor(args.workers)
        )
        # The bar's numbers come from leaderboard.progress (tqdm's own rate would count the
        # resumed episodes as this session's): done/total of the whole run, this session's rate.
        name = f"{args.agent} {split}"
        with tqdm(total=len(items), initial=skipped, desc=f"{name}: {progress(skipped, 0, len(items), 0.0).line()}",
                  disable=args.no_progress, dynamic_ncols=True, bar_format="{percentage:3.0f}%|{bar}| {desc}") as bar:
            started, recorded = time.monotonic(), [0]  # [0]: this session's records (bar.n stays put when disabled)

            def on_record(record):
                writer.write(record)
                recorded[0] += 1
                # Before update(), which draws it: the line never shows the previous count.
                line = progress(skipped, recorded[0], len(items), time.monotonic() - started).line()
                bar.set_description_str(f"{name}: {line}", refresh=False)
                bar.update(1)
            if todo:
                preload_in_background()  # the report's imports, while this process waits on workers
                execute(todo, config, executor, args.batch_size, on_record)
    files = build_report(out)
    print(f"results: {out / RESULTS_FILE}\nreport:  {files['html']}\n")
    print(files["markdown"].read_text())
    return 0


def load_run(run_dir: Path, benchmarks: BenchmarksFile | None = None) -> tuple[RunManifest, RunScores]:
    if not run_dir.is_dir():
        raise ResultsFileError(f"{run_dir}: no such run directory")
    manifest = RunManifest.load(run_dir)
    records = read_records(run_dir / RESULTS_FILE)
    if not records:
        raise ResultsFileError(f"{run_dir / RESULTS_FILE}: no episode records")
    benchmarks = benchmarks or active_benchmarks()
    videos: dict[tuple[str, str], list[str]] = defaultdict(list)
    for record in sorted(records, key=lambda r: (r.benchmark, r.task, r.episode)):
        if record.video:  # relative to run_dir
            videos[(record.benchmark, record.task)].append(record.video)
    scores = benchmark_scores(records, benchmarks)
    return manifest, RunScores(manifest.display_label(), scores, dict(videos), run_dir, manifest.training)


def _meta(manifest: RunManifest) -> str:
    commit = (manifest.git_commit or "unknown")[:10]
    privileged = " (privileged: reads the simulator)" if manifest.privileged else ""
    return (f"agent {manifest.agent_ref().spec}{privileged}, split {manifest.split}, seed {manifest.seed}, "
            f"invalid-action mode {manifest.invalid_action}, commit {commit}, "
            f"benchmarks.yaml {manifest.benchmarks_sha256[:10]}; command: {' '.join(manifest.command)}")


def build_report(run_dir: Path) -> dict[str, Path]:
    manifest, scores = load_run(run_dir)
    return write_report([scores], run_dir, f"GEA Suite leaderboard: {scores.label}", _meta(manifest))


def command_table(args: argparse.Namespace) -> int:
    files = build_report(args.run_dir)
    print(files["markdown"].read_text())
    return 0


def command_compare(args: argparse.Namespace) -> int:
    runs = [load_run(d) for d in args.run_dirs]
    labels = [r.label for _, r in runs]
    for i, (_, run) in enumerate(runs):
        if labels.count(run.label) > 1:
            run.label = f"{run.label} ({args.run_dirs[i].name})"
    scores = [r for _, r in runs]
    meta = "; ".join(f"{r.label}: {_meta(m)}" for m, r in runs)
    if args.out:
        prepare_out_dir(args.out)
        for run in scores:  # link videos relative to the comparison page
            run.videos = {k: [os.path.relpath(run.root / p, args.out) for p in v]
                          for k, v in (run.videos or {}).items()}
        files = write_report(scores, args.out, "GEA Suite leaderboard: comparison", meta)
        print(files["markdown"].read_text())
    else:
        from leaderboard.report import agents_table, main_table, task_table, to_markdown

        print(to_markdown(main_table(scores)))
        print(to_markdown(agents_table(scores)))
        keys = list(dict.fromkeys(s.benchmark for run in scores for s in run.benchmarks))
        for key in keys:
            print(to_markdown(task_table(scores, key)))
    return 0


def command_ls(args: argparse.Namespace) -> int:
    benchmarks = load_benchmarks(args.benchmarks_file)
    if args.benchmark:
        bench = benchmarks.benchmark(args.benchmark)
        print(f"{bench.key} ({bench.name}): splits {', '.join(bench.splits)}; {bench.episodes} episodes/task (paper)")
        for task in bench.tasks:
            print(f"  {bench.env_id(task)}")
        return 0
    print("benchmarks:")
    for bench in benchmarks.benchmarks.values():
        print(f"  {bench.key:<12} {bench.name:<12} {len(bench.tasks):>3} tasks  splits: {', '.join(bench.splits)}"
              f"  [{bench.category}; {bench.generalisation}]")
    print("suites:")
    for suite in benchmarks.suites.values():
        n = sum(len(v) for v in suite.tasks.values())
        print(f"  {suite.name:<12} {n:>3} tasks  split {suite.split}: {suite.description}")
    return 0


def command_validate(args: argparse.Namespace) -> int:
    benchmarks = load_benchmarks(args.benchmarks_file)
    n_tasks = sum(len(b.tasks) for b in benchmarks.benchmarks.values())
    print(f"{benchmarks.path}: ok ({len(benchmarks.benchmarks)} benchmarks, {n_tasks} tasks, "
          f"{len(benchmarks.suites)} suites; sha256 {benchmarks.sha256[:12]})")
    for key, source in benchmarks.sources.items():
        if source != str(benchmarks.path):
            print(f"  {key}: from {source}")
    return 0


def command_step_accuracy(args: argparse.Namespace) -> int:
    from leaderboard.step_accuracy import evaluate

    ref = resolve_agent(args.agent, args.agent_args)
    ref.build()  # fail before any data is read
    report = evaluate(ref, args.dataset, tolerance=args.tolerance, live=args.live,
                      max_episodes=args.episodes, layout=args.layout)
    if args.out:
        paths = report.write(args.out)
        print(f"results: {paths['json']}\n")
    print(report.to_markdown())
    return 0


def command_paired(args: argparse.Namespace) -> int:
    from leaderboard.paired import paired_report

    for run in (args.run_a, args.run_b):
        if not run.is_dir():
            raise ResultsFileError(f"{run}: no such run directory")
    tasks = set(_split_list(args.tasks)) or None
    print(paired_report(args.run_a, args.run_b, active_benchmarks(), tasks, args.reps, args.seed))
    return 0


def command_ends(args: argparse.Namespace) -> int:
    from leaderboard.ends import ends_report

    for run in args.runs:
        if not run.is_dir():
            raise ResultsFileError(f"{run}: no such run directory")
        print(ends_report(run) + "\n")
    return 0


COMMANDS = {"run": command_run, "ls": command_ls, "validate": command_validate, "table": command_table,
            "compare": command_compare, "paired": command_paired, "ends": command_ends,
            "step-accuracy": command_step_accuracy}


def dispatch(args: argparse.Namespace) -> int:
    """Run ``args.command``; a known failure is one line on stderr and exit status 2."""
    previous = active_benchmarks()
    try:
        if args.benchmarks_file:
            args.benchmarks_file = str(Path(args.benchmarks_file).resolve())
            register_benchmarks(args.benchmarks_file)  # its ids, and the file every command answers from
        return COMMANDS[args.command](args)
    except (BenchmarksConfigError, UnknownAgentError, ResultsFileError, UsageError, KeyError,
            MissingDependencyError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else str(err)
        print(f"gea-leaderboard {args.command}: error: {message}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as err:  # an optional extra (rliable, matplotlib, torch, ...) is missing
        missing = missing_extra(err, f"gea-leaderboard {args.command}")
        if missing is None:
            raise
        print(f"gea-leaderboard {args.command}: error: {missing}", file=sys.stderr)
        return 2
    finally:
        if active_benchmarks() is not previous:  # an in-process caller (a test) keeps its registration
            register_benchmarks(previous)
