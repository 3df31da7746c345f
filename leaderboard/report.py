"""Tables (Markdown, CSV, LaTeX), the bar plot and the HTML page of one or more runs.

One table model serves a single run and ``compare``: a column per run, beside the paper's GEA
number and prior work from benchmarks.yaml. The tables read scores, never episodes; the HTML page
(:mod:`leaderboard.html_report`) also lists each run's episodes from its directory.
"""

from __future__ import annotations

import csv
import importlib
import io
import threading
from dataclasses import dataclass
from pathlib import Path

from leaderboard.html_report import html_page
from leaderboard.metrics import BenchmarkScore

# What building a report imports that nothing before it does: seconds on a busy 2-core machine
# (rliable.library loads arch.univariate and scipy.stats), more than a short run's report itself.
REPORT_MODULES = ("rliable.library", "matplotlib.pyplot")


def preload_in_background() -> threading.Thread:
    """Import the report's heavy modules on a daemon thread, so that ``run`` loads them while its
    workers run episodes and its main process only waits on them; the report then finds them
    loaded (an import under way in this thread is waited for, not repeated)."""

    def load() -> None:
        try:
            importlib.import_module("matplotlib").use("Agg")  # as bar_plot does: headless
            for name in REPORT_MODULES:
                importlib.import_module(name)
        except ImportError:  # the report names the missing extra itself
            pass

    thread = threading.Thread(target=load, name="preload-report-modules", daemon=True)
    thread.start()
    return thread


@dataclass
class RunScores:
    label: str
    benchmarks: list[BenchmarkScore]
    videos: dict[tuple[str, str], list[str]] | None = None  # (benchmark, task) -> relative paths
    root: Path | None = None
    training: str | None = None  # the agent's training budget, from the run manifest


@dataclass
class Table:
    title: str
    headers: list[str]
    rows: list[list[str]]


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}"


def _with_ci(score: BenchmarkScore) -> str:
    text = _fmt(score.score)
    if score.mean_ci:
        text += f" [{score.mean_ci[0]:.1f}, {score.mean_ci[1]:.1f}]"
    if score.errors:
        text += f" ({score.errors} err)"
    return text


def _prior(score: BenchmarkScore) -> str:
    parts = []
    for p in score.prior_work:
        note = "" if p.comparable else ", not comparable"
        parts.append(f"{p.score:.1f} {p.method} ({p.kind[0].upper()}{note})")
    return "; ".join(parts) or "–"


def main_table(runs: list[RunScores]) -> Table:
    """The paper's zero-shot table: one row per benchmark, one score column per run (plus the
    IQM for a single run), beside the paper's GEA number and prior work."""
    by_run = [{s.benchmark: s for s in run.benchmarks} for run in runs]
    keys: list[str] = []
    for scores in by_run:
        keys += [k for k in scores if k not in keys]
    single = len(runs) == 1
    headers = ["Category", "Benchmark"] + [r.label for r in runs] + (["IQM [95% CI]"] if single else [])
    headers += ["GEA (paper)", "Prior work (paper)", "# Tasks (ours / paper)", "Generalisation"]
    rows = []
    for key in keys:
        ref = next(s[key] for s in by_run if key in s)
        row = [ref.category, ref.name] + [_with_ci(s[key]) if key in s else "–" for s in by_run]
        if single:
            row.append(_fmt(ref.iqm) + (f" [{ref.iqm_ci[0]:.1f}, {ref.iqm_ci[1]:.1f}]" if ref.iqm_ci else ""))
        row += [_fmt(ref.paper), _prior(ref), f"{len(ref.tasks)} / {ref.paper_num_tasks or '–'}", ref.generalisation]
        rows.append(row)
    return Table("Zero-shot generalisation (score in %, mean over tasks [95% bootstrap CI])", headers, rows)


def agents_table(runs: list[RunScores]) -> Table:
    """One row per (run, benchmark): the agent, its training budget, mean and IQM with CIs."""
    rows = []
    for run in runs:
        for score in run.benchmarks:
            iqm = _fmt(score.iqm) + (f" [{score.iqm_ci[0]:.1f}, {score.iqm_ci[1]:.1f}]" if score.iqm_ci else "")
            # Summed from the task scores: under --invalid-action noop a weak agent's junk is
            # counted, not hidden in its score; under raise it is 0 (such episodes are errors).
            invalid = sum(t.invalid_actions for t in score.tasks)
            rows.append([run.label, run.training or "not stated", score.name, f"{len(score.tasks)} / {score.episodes}",
                         _with_ci(score), iqm, str(invalid)])
    headers = ["Agent", "Training budget", "Benchmark", "Tasks / episodes", "Mean [95% CI]", "IQM [95% CI]",
               "Invalid actions"]
    return Table("Agents (score in %; IQM over task scores; 95% CIs resample each task's episodes; "
                 "invalid actions: summed over the episodes)", headers, rows)


def task_table(runs: list[RunScores], benchmark: str) -> Table:
    """Per-task breakdown of one benchmark, like the paper's appendix tables."""
    tasks: list[str] = []
    cells: list[dict[str, str]] = []
    paper: dict[str, float | None] = {}
    name = benchmark
    for run in runs:
        column = {}
        for score in run.benchmarks:
            if score.benchmark != benchmark:
                continue
            name = score.name
            for t in score.tasks:
                tasks += [t.task] if t.task not in tasks else []
                notes = [f"{t.errors} err"] * bool(t.errors)
                notes += [f"{t.invalid_actions} invalid"] * bool(t.invalid_actions)
                ci = f" [{t.ci[0]:.1f}, {t.ci[1]:.1f}]" if t.ci else ""
                column[t.task] = _fmt(t.score) + ci + (f" ({', '.join(notes)})" if notes else "")
                paper[t.task] = t.paper
        cells.append(column)
    headers = ["Task"] + [r.label for r in runs] + ["GEA (paper)"]
    rows = [[t] + [c.get(t, "–") for c in cells] + [_fmt(paper.get(t))] for t in tasks]
    return Table(f"{name}: per-task score (%) [95% bootstrap CI over the task's episodes]", headers, rows)


def to_markdown(table: Table) -> str:
    lines = [f"### {table.title}", "", "| " + " | ".join(table.headers) + " |",
             "|" + "|".join("---" for _ in table.headers) + "|"]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in table.rows]
    return "\n".join(lines) + "\n"


def scores_csv(runs: list[RunScores]) -> str:
    """Benchmark scores as numbers, one row per (run, benchmark)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["run", "benchmark", "name", "category", "score", "ci_low", "ci_high", "iqm", "iqm_ci_low",
                     "iqm_ci_high", "tasks", "episodes", "errors", "paper_gea"])
    for run in runs:
        for s in run.benchmarks:
            ci = s.mean_ci or (None, None)
            iqm_ci = s.iqm_ci or (None, None)
            writer.writerow([run.label, s.benchmark, s.name, s.category, _num(s.score), _num(ci[0]), _num(ci[1]),
                             _num(s.iqm), _num(iqm_ci[0]), _num(iqm_ci[1]), len(s.tasks), s.episodes, s.errors,
                             _num(s.paper)])
    return buffer.getvalue()


def tasks_csv(runs: list[RunScores]) -> str:
    """Per-task scores as numbers, one row per (run, benchmark, task)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["run", "benchmark", "task", "score", "success_rate", "mean_return", "mean_length", "episodes",
                     "errors", "invalid_actions", "paper_gea", "ci_low", "ci_high"])
    for run in runs:
        for s in run.benchmarks:
            for t in s.tasks:
                writer.writerow([run.label, s.benchmark, t.task, _num(t.score), _num(t.success_rate),
                                 _num(t.mean_return), _num(t.mean_length), t.episodes, t.errors, t.invalid_actions,
                                 _num(t.paper), _num(t.ci[0] if t.ci else None), _num(t.ci[1] if t.ci else None)])
    return buffer.getvalue()


def _num(value: float | None) -> str:
    return "" if value is None else f"{value:.4g}" if abs(value) < 1e-3 else f"{value:.4f}".rstrip("0").rstrip(".")


def _latex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                 ("–", "--"), ("[", "{[}"), ("]", "{]}")):
        text = text.replace(a, b)
    return text


def to_latex(table: Table) -> str:
    lines = [r"\begin{tabular}{" + "l" * len(table.headers) + "}", r"\toprule",
             " & ".join(rf"\textbf{{{_latex_escape(h)}}}" for h in table.headers) + r" \\", r"\midrule"]
    lines += [" & ".join(_latex_escape(c) for c in row) + r" \\" for row in table.rows]
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def bar_plot(runs: list[RunScores], path: Path) -> None:
    """Benchmark scores per run with 95% CIs, beside the paper's GEA numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys: list[str] = []
    for run in runs:
        keys += [s.benchmark for s in run.benchmarks if s.benchmark not in keys]
    width = 0.8 / (len(runs) + 1)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.6 * len(keys) * (len(runs) + 1) / 2), 3.2))
    x = np.arange(len(keys))
    names = {}
    paper = {}
    for i, run in enumerate(runs):
        scores = {s.benchmark: s for s in run.benchmarks}
        values, low, high = [], [], []
        for key in keys:
            s = scores.get(key)
            names[key] = s.name if s else names.get(key, key)
            if s is not None and s.paper is not None:
                paper[key] = s.paper
            values.append(s.score if s else 0.0)
            ci = s.mean_ci if s and s.mean_ci else (values[-1], values[-1])
            low.append(values[-1] - ci[0])
            high.append(ci[1] - values[-1])
        ax.bar(x + i * width, values, width, yerr=[low, high], capsize=3, label=run.label)
    ax.bar(x + len(runs) * width, [paper.get(k, 0.0) for k in keys], width, label="GEA (paper)", color="lightgrey")
    ax.set_xticks(x + width * len(runs) / 2, [names[k] for k in keys])
    ax.set_ylabel("score (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def write_report(runs: list[RunScores], out_dir: Path, title: str, meta: str = "") -> dict[str, Path]:
    """Write tables (md, csv, tex), the plot (png) and ``index.html`` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    tables = [main_table(runs), agents_table(runs)]
    keys: list[str] = []
    for run in runs:
        keys += [s.benchmark for s in run.benchmarks if s.benchmark not in keys]
    tables += [task_table(runs, key) for key in keys]
    files = {
        "markdown": out_dir / "results.md",
        "csv": out_dir / "results.csv",
        "latex": out_dir / "results.tex",
        "plot": out_dir / "scores.png",
        "html": out_dir / "index.html",
    }
    files["markdown"].write_text(f"# {title}\n\n{meta}\n\n" + "\n".join(to_markdown(t) for t in tables))
    files["csv"].write_text(scores_csv(runs))
    files["tasks_csv"] = out_dir / "tasks.csv"
    files["tasks_csv"].write_text(tasks_csv(runs))
    files["latex"].write_text("\n".join(f"% {t.title}\n" + to_latex(t) for t in tables))
    bar_plot(runs, files["plot"])
    files["html"].write_text(html_page(runs, tables, files["plot"].name, title, meta, keys))
    return files
