"""How a run's episodes ended (``gea-leaderboard ends RUN``): successes, time limits, and the
failures envs name in ``info["failure"]`` (Home: a wrong pick, too many collisions, a drop).

A score says how often an agent succeeds; this says what happens when it does not, which decides
what to fix: an agent that times out wanders or loops, one that ends early acts wrongly.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from leaderboard.results import RESULTS_FILE, EpisodeRecord, ResultsFileError, read_records

UNRECORDED = "unrecorded"  # an "ok" record from before the ``end`` field existed


def count_ends(records: list[EpisodeRecord]) -> dict[str, Counter[str]]:
    """benchmark -> Counter of ends over its "ok" episodes (errors are not episodes that ended)."""
    counts: dict[str, Counter[str]] = {}
    for record in records:
        if record.status == "ok":
            counts.setdefault(record.benchmark, Counter())[record.end or UNRECORDED] += 1
    return counts


def ends_report(run: Path) -> str:
    """Markdown: one line per benchmark, ends by frequency with their shares, and the mean length
    of the episodes that ended each way."""
    records = read_records(run / RESULTS_FILE)
    if not records:
        raise ResultsFileError(f"{run / RESULTS_FILE}: no episode records")
    lines = [f"How the episodes of {run} ended (count, share of the benchmark's ok episodes, mean length):", ""]
    for benchmark, counts in count_ends(records).items():
        total = sum(counts.values())
        lengths: dict[str, list[int]] = {}
        for record in records:
            if record.benchmark == benchmark and record.status == "ok":
                lengths.setdefault(record.end or UNRECORDED, []).append(record.length)
        parts = [f"{end} {n} ({100 * n / total:.1f}%, {sum(lengths[end]) / n:.1f} steps)"
                 for end, n in counts.most_common()]
        lines.append(f"- **{benchmark}** ({total} episodes): " + ", ".join(parts))
    return "\n".join(lines)
