"""``gea-leaderboard``: run / ls / validate / table / compare / paired / ends / step-accuracy.

Examples::

    gea-leaderboard run --agent expert --suite smoke --out runs/smoke-expert
    gea-leaderboard run --agent random --benchmarks babyai,metaworld --split test --episodes 2 \\
        --workers 2 --seed 0 --out runs/random
    gea-leaderboard table runs/smoke-expert
    gea-leaderboard compare runs/smoke-expert runs/smoke-random --out runs/compare
    gea-leaderboard paired runs/smoke-expert runs/smoke-random --tasks GoToRedBall,reach
    gea-leaderboard ends runs/random
    gea-leaderboard step-accuracy --agent random --dataset data/miniwob-test --out runs/miniwob-steps-random
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gea_api.cli import DefaultsHelpFormatter


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


AGENT_ARGS_HELP = ("the agent's options, key=value separated by commas (e.g. --agent sb3 --agent-args "
                   "path=babyai-GoToRedBallNoDists-ppo,sample=true); an unknown key lists the valid ones")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gea-leaderboard", description=__doc__.split("\n")[0],
                                     formatter_class=DefaultsHelpFormatter)
    parser.add_argument("--benchmarks-file", help="benchmarks YAML (default: the packaged gea_envs/benchmarks.yaml)")
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", help="run an agent on benchmark episodes (resumes an existing --out)")
    run.add_argument("--agent", required=True, help="expert | random | sb3 | gea | bc | module.path:Factory "
                     "(the old spellings keep working: sb3:PATH[,sample], gea:PATH[,temperature=T], "
                     "bc:PATH[,sample] with the shipped bc:babyai, bc:metaworld)")
    run.add_argument("--agent-args", help=AGENT_ARGS_HELP)
    run.add_argument("--suite", help="a suite of benchmarks.yaml (e.g. smoke, paper)")
    run.add_argument("--benchmarks", help="comma-separated benchmark keys (e.g. babyai,metaworld)")
    run.add_argument("--tasks", help="comma-separated task names (within the chosen benchmarks)")
    run.add_argument("--split", help="split to evaluate (default: the suite's, else test)")
    run.add_argument("--episodes", type=_positive_int, help="episodes per task (default: suite / paper protocol)")
    run.add_argument("--seed", type=_non_negative_int, default=0, help="run seed; episode seeds derive from it")
    run.add_argument("--workers", type=_positive_int, default=1, help="worker processes")
    run.add_argument("--batch-size", type=_positive_int, default=1, help="envs per worker stepped in lockstep")
    run.add_argument("--executor", choices=("local", "ray"), default="local",
                     help="local worker processes or Ray actors")
    run.add_argument("--ray-address", help="address of an existing Ray cluster (default: start a local one)")
    run.add_argument("--max-steps", type=_positive_int, help="override every task's time limit")
    run.add_argument("--video-episodes", type=_non_negative_int, default=1, help="mp4 of the first K episodes per task")
    run.add_argument("--invalid-action", choices=("raise", "noop"), default="raise",
                     help="an invalid text action: raise (the episode is an error, as the paper's constrained "
                     "decoding never emits one) or noop (a counted no-op step; the episode is scored)")
    run.add_argument("--label", help="name of this run in tables (default: the agent spec)")
    run.add_argument("--out", required=True, type=Path, help="output directory (results, tables, plot, HTML)")
    run.add_argument("--no-progress", action="store_true")
    run.add_argument("--retry-errors", action="store_true",
                     help="on resume, re-run episodes recorded as errors (default: they stay errors)")

    ls = commands.add_parser("ls", help="list benchmarks, tasks, splits and suites")
    ls.add_argument("benchmark", nargs="?", help="list this benchmark's tasks")

    commands.add_parser("validate", help="validate benchmarks.yaml")

    table = commands.add_parser("table", help="rebuild tables, plot and HTML of a run from its results")
    table.add_argument("run_dir", type=Path)

    compare = commands.add_parser("compare", help="several runs side by side")
    compare.add_argument("run_dirs", type=Path, nargs="+")
    compare.add_argument("--out", type=Path, help="write tables/plot/HTML here (default: print Markdown)")

    paired = commands.add_parser("paired", help="score difference of two runs on the same episodes, with a paired "
                                 "bootstrap CI")
    paired.add_argument("run_a", type=Path)
    paired.add_argument("run_b", type=Path)
    paired.add_argument("--tasks", help="comma-separated task names (default: every task both runs have)")
    paired.add_argument("--reps", type=_positive_int, default=5000, help="bootstrap resamples")
    paired.add_argument("--seed", type=_non_negative_int, default=0, help="bootstrap seed")

    ends = commands.add_parser("ends", help="how each run's episodes ended: success, time limit, or the failure "
                               "the env names (Home: wrong_pick, collisions, ...)")
    ends.add_argument("runs", type=Path, nargs="+")
    steps = commands.add_parser("step-accuracy", help="offline per-step accuracy against recorded UI trajectories "
                                "(the paper's AndroidControl metric)")
    steps.add_argument("--agent", required=True, help="expert | random | module.path:Factory | ...")
    steps.add_argument("--agent-args", help=AGENT_ARGS_HELP)
    steps.add_argument("--dataset", required=True, type=Path, help="gea-collect directory or AndroidControl export")
    steps.add_argument("--layout", choices=("auto", "gea", "androidcontrol"), default="auto",
                       help="dataset layout (auto: detected)")
    steps.add_argument("--tolerance", type=_non_negative_int, default=5, help="tap tolerance in patches (paper: 5)")
    steps.add_argument("--episodes", type=_positive_int, help="at most this many episodes per task")
    steps.add_argument("--live", action="store_true",
                       help="replay recorded miniwob episodes in the simulator (needed by the DOM expert)")
    steps.add_argument("--out", type=Path, help="write step_accuracy.json and step_accuracy.md here")
    for command in commands.choices.values():
        command.formatter_class = DefaultsHelpFormatter
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # Imported only now: --help and usage errors need no simulator package, and the benchmarks
    # file is known before any command reads it (leaderboard.commands registers it).
    from leaderboard.commands import dispatch

    return dispatch(args)


if __name__ == "__main__":
    sys.exit(main())
