"""How a run's episodes ended (``gea-leaderboard ends RUN``): successes, time limits, and the
failures envs name in ``info["failure"]`` (Home: a wrong pick, too many collisions, a drop).

A score says how often an agent succeeds; this says what happens when it does not, which decides
what to fix: an agent that times out wanders or loops, one that ends early acts wrongly.
"""

from __future__ import annotations

from pathlib import Path

from leaderboard.results import RESULTS_FILE, EpisodeRecord, ResultsFileError, read_records

UNRECORDED = "unrecorded"  # an "ok" record from before the ``end`` field existed


def lengths_by_end(records: list[EpisodeRecord]) -> dict[str, dict[str, list[int]]]:
    """benchmark -> end -> the lengths of its "ok" episodes that ended so (errors did not end: they failed)."""
    grouped: dict[str, dict[str, list[int]]] = {}
    for record in records:
        if record.status == "ok":
            grouped.setdefault(record.benchmark, {}).setdefault(record.end or UNRECORDED, []).append(record.length)
    return grouped


def ends_report(run: Path) -> str:
    """Markdown: one line per benchmark, ends by frequency with their shares, and the mean length
    of the episodes that ended each way."""
    records = read_records(run / RESULTS_FILE)
    if not records:
        raise ResultsFileError(f"{run / RESULTS_FILE}: no episode records")
    lines = [f"How the episodes of {run} ended (count, share of the benchmark's ok episodes, mean length):", ""]
    for benchmark, ends in lengths_by_end(records).items():
        total = sum(len(lengths) for lengths in ends.values())
        parts = [f"{end} {len(lengths)} ({100 * len(lengths) / total:.1f}%, {sum(lengths) / len(lengths):.1f} steps)"
                 for end, lengths in sorted(ends.items(), key=lambda item: -len(item[1]))]
        lines.append(f"- **{benchmark}** ({total} episodes): " + ", ".join(parts))
    return "\n".join(lines)
