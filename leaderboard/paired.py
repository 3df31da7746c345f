"""Paired difference of two runs on the same test episodes (``gea-leaderboard paired A B``).

Two agents scored on the same episodes (same benchmarks file, split and run seed, hence the same
episode seeds) differ by less than their separate intervals suggest: an episode that is hard for
one is usually hard for the other. The paired bootstrap resamples, within each task, one set of
episode indices and applies it to **both** runs, so the shared difficulty cancels; the statistic
is the benchmark score of A minus that of B (each task scored by the benchmark's own rule, then
averaged over tasks, as the leaderboard's score). Only the episodes both runs recorded count, and
an episode whose seed differs between the runs is refused: it is not the same episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gea_envs.benchmarks import BenchmarksFile
from leaderboard.metrics import BOOTSTRAP_REPS, task_values
from leaderboard.results import RESULTS_FILE, EpisodeRecord, ResultsFileError, read_records


@dataclass
class PairedDifference:
    benchmark: str
    tasks: dict[str, float]  # task -> score(A) - score(B), points
    episodes: int  # paired episodes used
    difference: float  # mean over tasks, points
    ci: tuple[float, float]  # 95% percentile interval of the paired bootstrap


def _by_task(records: list[EpisodeRecord]) -> dict[tuple[str, str], dict[int, EpisodeRecord]]:
    grouped: dict[tuple[str, str], dict[int, EpisodeRecord]] = {}
    for record in records:
        grouped.setdefault((record.benchmark, record.task), {})[record.episode] = record
    return grouped


def paired_differences(records_a: list[EpisodeRecord], records_b: list[EpisodeRecord],
                       benchmarks: BenchmarksFile, tasks: set[str] | None = None,
                       reps: int = BOOTSTRAP_REPS, seed: int = 0) -> list[PairedDifference]:
    """Per benchmark, score(A) - score(B) over the episodes both runs have, with a paired bootstrap CI."""
    a, b = _by_task(records_a), _by_task(records_b)
    common = sorted(key for key in set(a) & set(b) if not tasks or key[1] in tasks)
    if not common:
        raise ResultsFileError("the two runs have no task in common" + (f" among {sorted(tasks)}" if tasks else ""))
    rng = np.random.default_rng(seed)
    results = []
    for benchmark in dict.fromkeys(key[0] for key in common):
        bench = benchmarks.benchmarks.get(benchmark)
        task_points, boot, episodes = {}, np.zeros(reps), 0
        names = [task for key, task in common if key == benchmark]
        for task in names:
            runs = a[(benchmark, task)], b[(benchmark, task)]
            shared = sorted(set(runs[0]) & set(runs[1]))
            for episode in shared:
                if runs[0][episode].seed != runs[1][episode].seed:
                    raise ResultsFileError(
                        f"{benchmark}/{task} episode {episode} has seed {runs[0][episode].seed} in one run and "
                        f"{runs[1][episode].seed} in the other: not the same episode (another split, run seed or "
                        f"benchmarks file); a paired comparison needs runs made with the same ones")
            values = [task_values(bench, task, [run[e] for e in shared]) for run in runs]
            task_points[task] = values[0].score - values[1].score
            index = rng.integers(0, len(shared), size=(reps, len(shared)))
            boot += (values[0].score_of_mean(values[0].values[index].mean(axis=1))
                     - values[1].score_of_mean(values[1].values[index].mean(axis=1)))
            episodes += len(shared)
        boot /= len(names)
        low, high = np.percentile(boot, [2.5, 97.5])
        results.append(PairedDifference(benchmark, task_points, episodes,
                                        float(np.mean(list(task_points.values()))), (float(low), float(high))))
    return results


def paired_report(run_a: Path, run_b: Path, benchmarks: BenchmarksFile, tasks: set[str] | None = None,
                  reps: int = BOOTSTRAP_REPS, seed: int = 0) -> str:
    """Markdown: one line per benchmark, then the per-task differences."""
    records = []
    for run in (run_a, run_b):
        found = read_records(run / RESULTS_FILE)
        if not found:
            raise ResultsFileError(f"{run / RESULTS_FILE}: no episode records")
        records.append(found)
    lines = [f"Paired difference, {run_a} minus {run_b} (points; 95% CI of a paired bootstrap over the same "
             f"episodes, {reps:,} resamples):", ""]
    for result in paired_differences(records[0], records[1], benchmarks, tasks, reps, seed):
        lines.append(f"- **{result.benchmark}** ({len(result.tasks)} tasks, {result.episodes} paired episodes): "
                     f"**{result.difference:+.1f} [{result.ci[0]:+.1f}, {result.ci[1]:+.1f}]**")
        lines.append("  " + ", ".join(f"{task} {value:+.1f}" for task, value in result.tasks.items()))
    return "\n".join(lines)
