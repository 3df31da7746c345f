"""Scores from episode records: success rates, the benchmarks' normalised scores, bootstrap CIs.

A task's score is a function of the mean of one number per episode (errors included):

- success benchmarks: the success rate, ``100 * mean(success)``;
- ``minmax`` (Procgen, Cobbe et al. 2020): ``100 * (mean return - random) / (reference - random)``;
- ``abs_human`` (Atari, the paper's protocol after Lee et al. 2022 and Reed et al. 2022):
  ``100 * |mean return - random| / (human - random)`` — the game's mean return over its
  rollouts is normalised, not each episode: a random agent then scores ~0, where the mean of
  per-episode ``|.|`` would credit every episode below the random score.

A benchmark's score is the mean over its tasks of the task scores (the paper's number); the IQM
is the interquartile mean over the same task scores. Both come with 95% stratified-bootstrap
CIs that resample each task's own episodes (every one of them, however many each task has) and
then recompute the task scores, so a CI describes exactly the score printed beside it. An
episode recorded as an error counts as a failure (success benchmarks) or as a return equal to
the task's random score (normalised benchmarks: normalised 0), and is counted in ``errors``.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from gea_envs.benchmarks import BenchmarkConfig, BenchmarksFile
from leaderboard.results import EpisodeRecord

BOOTSTRAP_REPS = 2000
CI_PERCENTILES = (2.5, 97.5)
IQM_TRIM = 0.25  # the interquartile mean drops the lowest and the highest quarter of the tasks
# Bootstrap draws are made in blocks of at most this many indices, so that tasks with many
# episodes do not need a (reps x episodes) index array at once.
_BLOCK_INDICES = 2_000_000


def normalized_score(bench: BenchmarkConfig, task: str, success: bool, episode_return: float) -> float:
    """The ``normalized_score`` recorded with one episode: its success, or the linear (signed)
    normalisation ``(return - random) / (reference - random)`` of its return.

    This is per episode information only. The score of an ``abs_human`` game takes ``|.|`` of
    its mean return's normalisation (see :class:`TaskValues`), which is not the mean of
    per-episode ``|.|``; the recorded value is signed so that its mean over a game's episodes
    is that game's signed normalised mean return.
    """
    if bench.normalizer is None:
        return float(success)
    config = bench.task(task)
    low, high = config.random_score, config.reference_score
    assert low is not None and high is not None and high != low  # validated on load
    return (episode_return - low) / (high - low)


@dataclass(frozen=True)
class TaskValues:
    """One task's episodes as the numbers its score is a function of.

    ``values`` holds one number per episode (success as 0/1, or the return); the task's percent
    score is ``100 * f((mean(values) - low) / (high - low))`` with ``f = abs`` for ``abs_human``
    and the identity otherwise (success: ``low=0, high=1``).
    """

    values: np.ndarray
    low: float = 0.0
    high: float = 1.0
    absolute: bool = False

    def score_of_mean(self, mean: np.ndarray | float) -> np.ndarray:
        linear = (np.asarray(mean, dtype=float) - self.low) / (self.high - self.low)
        return 100.0 * (np.abs(linear) if self.absolute else linear)

    @property
    def score(self) -> float:
        return float(self.score_of_mean(self.values.mean()))


def task_values(bench: BenchmarkConfig | None, task: str, records: list[EpisodeRecord]) -> TaskValues:
    """The per-episode numbers of one task under its benchmark's scoring rule.

    A benchmark or task that ``benchmarks.yaml`` no longer declares (a results file read with
    another file) falls back to the mean of the recorded per-episode ``normalized_score``.
    """
    ordered = sorted(records, key=lambda r: r.episode)
    if bench is None or task not in bench.tasks:
        return TaskValues(np.array([r.normalized_score if r.status == "ok" else 0.0 for r in ordered], dtype=float))
    if bench.normalizer is None:
        return TaskValues(np.array([float(r.success) if r.status == "ok" else 0.0 for r in ordered], dtype=float))
    config = bench.task(task)
    low, high = config.random_score, config.reference_score
    assert low is not None and high is not None  # validated on load
    # An error has no return; it counts as a random-level one (normalised 0), as it counts as a
    # failure on a success benchmark.
    returns = [r.episode_return if r.status == "ok" else low for r in ordered]
    return TaskValues(np.array(returns, dtype=float), low=low, high=high, absolute=bench.normalizer == "abs_human")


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
    ci: tuple[float, float] | None = None  # 95% bootstrap CI of ``score`` over this task's episodes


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


def _group(records: list[EpisodeRecord]) -> dict[tuple[str, str], list[EpisodeRecord]]:
    grouped: dict[tuple[str, str], list[EpisodeRecord]] = defaultdict(list)
    for record in records:
        grouped[(record.benchmark, record.task)].append(record)
    return grouped


def task_scores(records: list[EpisodeRecord], benchmarks: BenchmarksFile) -> dict[tuple[str, str], TaskScore]:
    grouped = _group(records)

    def declared_order(item: tuple[tuple[str, str], list[EpisodeRecord]]) -> tuple[int, int, str, str]:
        (key, task), _ = item
        bench = benchmarks.benchmarks.get(key)
        keys = list(benchmarks.benchmarks)
        tasks = list(bench.tasks) if bench else []
        return (keys.index(key) if bench else len(keys), tasks.index(task) if task in tasks else len(tasks), key, task)

    scores = {}
    for (key, task), group in sorted(grouped.items(), key=declared_order):
        ok = [r for r in group if r.status == "ok"]
        bench = benchmarks.benchmarks.get(key)
        paper = bench.tasks[task].paper_score if bench and task in bench.tasks else None
        values = task_values(bench, task, group)
        scores[(key, task)] = TaskScore(
            benchmark=key,
            task=task,
            episodes=len(group),
            errors=len(group) - len(ok),
            score=values.score,
            ci=task_ci(values),
            success_rate=100.0 * sum(r.success for r in ok) / len(group),
            mean_return=float(np.mean([r.episode_return for r in ok])) if ok else float("nan"),
            mean_length=float(np.mean([r.length for r in ok])) if ok else float("nan"),
            invalid_actions=sum(r.invalid_actions for r in group),
            paper=paper,
        )
    return scores


Aggregates = dict[str, tuple[float, tuple[float, float] | None]]


def _aggregate(task_scores_: np.ndarray) -> np.ndarray:
    """[mean, IQM] over the last axis (tasks). The IQM is rliable's (scipy's ``trim_mean`` with
    0.25: ``int(0.25 * n)`` tasks cut at each end), written out so that it runs on the
    bootstrap's (reps x tasks) array in one call."""
    n = task_scores_.shape[-1]
    cut = int(IQM_TRIM * n)
    middle = np.sort(task_scores_, axis=-1)[..., cut:n - cut]
    return np.stack([task_scores_.mean(axis=-1), middle.mean(axis=-1)], axis=-1)


def _score_rows(tasks: list[TaskValues], means: np.ndarray) -> np.ndarray:
    """Task scores from per-task mean values; ``means`` is (..., tasks)."""
    return np.stack([t.score_of_mean(means[..., j]) for j, t in enumerate(tasks)], axis=-1)


def _bootstrap_rliable(tasks: list[TaskValues], reps: int, seed: int) -> np.ndarray:
    """(2, 2) [[mean low, IQM low], [mean high, IQM high]] from rliable's stratified bootstrap:
    it resamples episodes (rows) within each task (column) of an (episodes x tasks) matrix, and
    the function recomputes the task scores from each resampled matrix."""
    from rliable import library as rly

    matrix = np.stack([t.values for t in tasks], axis=1)

    def aggregate(resampled: np.ndarray) -> np.ndarray:
        return _aggregate(_score_rows(tasks, resampled.mean(axis=0)))

    state = np.random.get_state()
    np.random.seed(seed)  # rliable draws bootstrap samples from numpy's global RNG
    try:
        _, intervals = rly.get_interval_estimates(
            {"run": matrix}, aggregate, reps=reps, confidence_interval_size=0.95, method="percentile")
    finally:
        np.random.set_state(state)
    return np.asarray(intervals["run"], dtype=float)


def _bootstrap_numpy(tasks: list[TaskValues], reps: int, seed: int) -> np.ndarray:
    """The same stratified percentile bootstrap for tasks with different episode counts, which
    rliable's (episodes x tasks) arrays cannot hold: each task's episodes are resampled with
    replacement to its own count, ``reps`` times."""
    rng = np.random.default_rng(seed)
    means = np.empty((reps, len(tasks)))
    for j, t in enumerate(tasks):
        n = len(t.values)
        block = max(1, _BLOCK_INDICES // n)
        for start in range(0, reps, block):
            stop = min(reps, start + block)
            means[start:stop, j] = t.values[rng.integers(0, n, size=(stop - start, n))].mean(axis=1)
    stats = _aggregate(_score_rows(tasks, means))  # (reps, 2)
    return np.percentile(stats, CI_PERCENTILES, axis=0)


def bootstrap_aggregates(tasks: list[TaskValues], reps: int = BOOTSTRAP_REPS, seed: int = 0) -> Aggregates:
    """Mean and IQM over tasks of the task scores, each with a 95% stratified-bootstrap CI.

    The point is computed from every episode and is the reported score; the CI resamples every
    episode of each task. Equal episode counts use rliable; unequal counts the numpy bootstrap
    (tested to agree with rliable's). No CI (``None``) while some task has fewer than 2 episodes:
    a bootstrap would treat that task's score as certain.
    """
    point = _aggregate(np.array([t.score for t in tasks]))
    counts = {len(t.values) for t in tasks}
    if min(counts) < 2:
        return {"mean": (float(point[0]), None), "iqm": (float(point[1]), None)}
    intervals = _bootstrap_rliable(tasks, reps, seed) if len(counts) == 1 else _bootstrap_numpy(tasks, reps, seed)
    return {
        "mean": (float(point[0]), (float(intervals[0][0]), float(intervals[1][0]))),
        "iqm": (float(point[1]), (float(intervals[0][1]), float(intervals[1][1]))),
    }


def task_ci(values: TaskValues, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, float] | None:
    """95% percentile-bootstrap CI of one task's score, resampling its episodes (None under 2 episodes).

    The same resampling as the benchmark CIs, on one task: per-level comparisons (is RL's gain on
    this level outside the noise?) read it. A task whose episodes all agree gets a zero-width interval.
    """
    if len(values.values) < 2:
        return None
    low, high = _bootstrap_numpy([values], reps, seed)[:, 0]
    return float(low), float(high)


def benchmark_scores(records: list[EpisodeRecord], benchmarks: BenchmarksFile) -> list[BenchmarkScore]:
    per_task = task_scores(records, benchmarks)
    grouped = _group(records)
    results = []
    for key in sorted({r.benchmark for r in records}, key=lambda k: list(benchmarks.benchmarks).index(k)
                      if k in benchmarks.benchmarks else len(benchmarks.benchmarks)):
        tasks = [s for (k, _), s in per_task.items() if k == key]
        bench = benchmarks.benchmarks.get(key)
        # Tasks sorted by name: the column order rliable's resampling has always used, so
        # equal-count runs keep the CIs they were published with.
        values = [task_values(bench, task, grouped[(key, task)]) for task in sorted(t.task for t in tasks)]
        aggregates = bootstrap_aggregates(values)
        score = BenchmarkScore(
            benchmark=key,
            name=bench.name if bench else key,
            category=bench.category if bench else "",
            generalisation=bench.generalisation if bench else "",
            tasks=tasks,
            score=aggregates["mean"][0],  # the CI's own point: the mean over tasks of the task scores
            mean_ci=aggregates["mean"][1],
            iqm=aggregates["iqm"][0],
            iqm_ci=aggregates["iqm"][1],
            episodes=sum(t.episodes for t in tasks),
            errors=sum(t.errors for t in tasks),
            paper=bench.paper_score if bench else None,
            paper_num_tasks=bench.paper_num_tasks if bench else None,
            prior_work=list(bench.prior_work) if bench else [],
            score_kind="success" if not bench or bench.normalizer is None else "normalized",
        )
        results.append(score)
    return results
