"""Scores from episode records: success rates, normalised scores, rliable aggregates.

A benchmark's score is the mean over its tasks of the per-task mean episode score (success in
%, or the normalised score in % where benchmarks.yaml declares a normaliser) — the paper's
number. Aggregates with uncertainty come from ``rliable``: the mean and the IQM over
(episodes x tasks), each with a stratified-bootstrap 95% CI. An episode recorded as an error
scores 0 and is counted in ``errors``.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from gea_envs.benchmarks import BenchmarkConfig, BenchmarksFile
from leaderboard.results import EpisodeRecord

BOOTSTRAP_REPS = 2000


def normalized_score(bench: BenchmarkConfig, task: str, success: bool, episode_return: float) -> float:
    """Episode score in [0, 1]-ish units: success, or the benchmark's normaliser of the return.

    ``minmax``: ``(s - random) / (reference - random)`` (Procgen, Cobbe et al. 2020);
    ``abs_human``: ``|s - random| / (human - random)`` (the paper's Atari protocol).
    """
    if bench.normalizer is None:
        return float(success)
    config = bench.task(task)
    low, high = config.random_score, config.reference_score
    assert low is not None and high is not None  # validated on load
    if bench.normalizer == "minmax":
        return (episode_return - low) / (high - low)
    return abs(episode_return - low) / (high - low)


def episode_score(record: EpisodeRecord) -> float:
    """Percent score of one episode (errors score 0)."""
    return 0.0 if record.status != "ok" else 100.0 * record.normalized_score


@dataclass
class TaskScore:
    benchmark: str
    task: str
    episodes: int
    errors: int
    score: float  # percent
    success_rate: float  # percent
    mean_return: float
    mean_length: float
    invalid_actions: int
    paper: float | None = None


@dataclass
class BenchmarkScore:
    benchmark: str
    name: str
    category: str
    generalisation: str
    tasks: list[TaskScore]
    score: float  # mean over tasks, percent
    mean_ci: tuple[float, float] | None = None
    iqm: float | None = None
    iqm_ci: tuple[float, float] | None = None
    episodes: int = 0
    errors: int = 0
    paper: float | None = None
    paper_num_tasks: str | None = None
    prior_work: list = field(default_factory=list)
    score_kind: str = "success"


def task_scores(records: list[EpisodeRecord], benchmarks: BenchmarksFile) -> dict[tuple[str, str], TaskScore]:
    grouped: dict[tuple[str, str], list[EpisodeRecord]] = defaultdict(list)
    for record in records:
        grouped[(record.benchmark, record.task)].append(record)
    def declared_order(item: tuple[tuple[str, str], list[EpisodeRecord]]) -> tuple[int, int, str, str]:
        (key, task), _ = item
        bench = benchmarks.benchmarks.get(key)
        keys = list(benchmarks.benchmarks)
        tasks = list(bench.tasks) if bench else []
        return (keys.index(key) if bench else len(keys), tasks.index(task) if task in tasks else len(tasks), key, task)

    scores = {}
    for (key, task), group in sorted(grouped.items(), key=declared_order):
        ok = [r for r in group if r.status == "ok"]
        paper = None
        if key in benchmarks.benchmarks and task in benchmarks.benchmarks[key].tasks:
            paper = benchmarks.benchmarks[key].tasks[task].paper_score
        scores[(key, task)] = TaskScore(
            benchmark=key,
            task=task,
            episodes=len(group),
            errors=len(group) - len(ok),
            score=float(np.mean([episode_score(r) for r in group])),
            success_rate=100.0 * sum(r.success for r in ok) / len(group),
            mean_return=float(np.mean([r.episode_return for r in ok])) if ok else float("nan"),
            mean_length=float(np.mean([r.length for r in ok])) if ok else float("nan"),
            invalid_actions=sum(r.invalid_actions for r in group),
            paper=paper,
        )
    return scores


def score_matrix(records: list[EpisodeRecord]) -> np.ndarray:
    """(episodes x tasks) percent scores; ragged tasks are cut to the smallest episode count."""
    by_task: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for record in records:
        by_task[record.task].append((record.episode, episode_score(record)))
    columns = [[s for _, s in sorted(v)] for _, v in sorted(by_task.items())]
    rows = min(len(c) for c in columns)
    return np.array([c[:rows] for c in columns], dtype=float).T


def rliable_aggregates(matrix: np.ndarray, seed: int = 0) -> dict[str, tuple[float, tuple[float, float]]]:
    """Mean and IQM with stratified-bootstrap 95% CIs (rliable), over an (episodes x tasks) matrix."""
    from rliable import library as rly
    from rliable import metrics as rly_metrics

    def aggregate(scores: np.ndarray) -> np.ndarray:
        return np.array([rly_metrics.aggregate_mean(scores), rly_metrics.aggregate_iqm(scores)])

    state = np.random.get_state()
    np.random.seed(seed)  # rliable draws bootstrap samples from numpy's global RNG
    try:
        points, intervals = rly.get_interval_estimates({"run": matrix}, aggregate, reps=BOOTSTRAP_REPS)
    finally:
        np.random.set_state(state)
    point, interval = points["run"], intervals["run"]
    return {
        "mean": (float(point[0]), (float(interval[0][0]), float(interval[1][0]))),
        "iqm": (float(point[1]), (float(interval[0][1]), float(interval[1][1]))),
    }


def benchmark_scores(records: list[EpisodeRecord], benchmarks: BenchmarksFile) -> list[BenchmarkScore]:
    per_task = task_scores(records, benchmarks)
    results = []
    for key in sorted({r.benchmark for r in records}, key=lambda k: list(benchmarks.benchmarks).index(k)
                      if k in benchmarks.benchmarks else len(benchmarks.benchmarks)):
        bench_records = [r for r in records if r.benchmark == key]
        tasks = [s for (k, _), s in per_task.items() if k == key]
        bench = benchmarks.benchmarks.get(key)
        score = BenchmarkScore(
            benchmark=key,
            name=bench.name if bench else key,
            category=bench.category if bench else "",
            generalisation=bench.generalisation if bench else "",
            tasks=tasks,
            score=float(np.mean([t.score for t in tasks])),
            episodes=len(bench_records),
            errors=sum(t.errors for t in tasks),
            paper=bench.paper_score if bench else None,
            paper_num_tasks=bench.paper_num_tasks if bench else None,
            prior_work=list(bench.prior_work) if bench else [],
            score_kind="success" if not bench or bench.normalizer is None else "normalized",
        )
        matrix = score_matrix(bench_records)
        if matrix.shape[0] >= 2:
            aggregates = rliable_aggregates(matrix)
            _, score.mean_ci = aggregates["mean"]
            score.iqm, score.iqm_ci = aggregates["iqm"]
        results.append(score)
    return results
