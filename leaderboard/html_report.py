"""``index.html`` of one run or a comparison: one self-contained page (inline CSS and JS, no
network) that reads at 1300 px.

From the top: a table of what was run (agent, label, training budget, split, episodes, seed,
invalid-action mode, commit); the main table with the paper's columns; the bar plot with CIs;
the agents table; then per benchmark a heat map of the task scores across runs (when there are
several), the per-task table (sortable: click a header) and one block per task with its first
videos as ``<video>`` players and its episodes' outcomes (success / failure / error with its
message) in a ``<details>``.
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from leaderboard.results import RESULTS_FILE, EpisodeRecord, ResultsFileError, RunManifest, read_records

if TYPE_CHECKING:
    from leaderboard.report import RunScores, Table

VIDEOS_PER_TASK = 3  # players per task and run; the rest are links (a page of 50 players stalls)
MESSAGE_CHARS = 160  # an error's last line, shown in the outcome table (the whole text folds out)

CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;padding:16px 24px;
  max-width:1280px;color:#1d1d1f;box-sizing:border-box}
h1{font-size:22px;margin:8px 0 12px}h2{font-size:18px;margin:28px 0 8px;border-bottom:2px solid #e5e5e5}
h3{font-size:15px;margin:18px 0 6px}h4{font-size:14px;margin:0 0 6px}
.scroll{overflow-x:auto;max-width:100%}
table{border-collapse:collapse;margin:6px 0 12px;font-size:13px}
td,th{border:1px solid #d6d6d6;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f3f3f3;position:sticky;top:0}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
table.sortable th{cursor:pointer;user-select:none}table.sortable th:after{content:" \\2195";color:#aaa}
table.sortable th.asc:after{content:" \\25B2";color:#333}table.sortable th.desc:after{content:" \\25BC";color:#333}
table.heatmap td.cell{text-align:center;min-width:64px;font-variant-numeric:tabular-nums}
nav a{margin-right:12px}
.task{border:1px solid #e0e0e0;border-radius:6px;padding:8px 10px;margin:8px 0}
.task .scores span{display:inline-block;margin-right:14px}
.players{display:flex;flex-wrap:wrap;gap:10px;margin:6px 0}
figure{margin:0;font-size:12px;color:#555}video{display:block;width:160px;height:160px;background:#000}
.ok{color:#0a7d28}.failure{color:#a15c00}.error{color:#b00020;font-weight:600}
details>summary{cursor:pointer;margin:4px 0}pre{white-space:pre-wrap;font-size:12px;margin:2px 0}
#plot{max-width:100%}
"""

# Click a header of a sortable table: its rows sort by that column, numbers by value (a cell
# such as "87.5 (2 err)" sorts as 87.5; "–" last), text alphabetically; a second click reverses.
SORT_JS = """
document.querySelectorAll('table.sortable').forEach(function (table) {
  table.querySelectorAll('th').forEach(function (th, col) {
    th.addEventListener('click', function () {
      var asc = !th.classList.contains('asc');
      table.querySelectorAll('th').forEach(function (h) { h.classList.remove('asc', 'desc'); });
      th.classList.add(asc ? 'asc' : 'desc');
      var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      function key(row) { var t = row.cells[col].textContent.trim(), v = parseFloat(t);
        return isNaN(v) ? [1, t.toLowerCase()] : [0, v]; }
      rows.sort(function (a, b) { var x = key(a), y = key(b);
        if (x[0] !== y[0]) return x[0] - y[0];
        var c = x[1] < y[1] ? -1 : x[1] > y[1] ? 1 : 0; return asc ? c : -c; });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


@dataclass
class RunDetails:
    """What the page shows beside a run's scores: its manifest and its episode records."""

    manifest: RunManifest | None
    records: list[EpisodeRecord]


def load_details(root: Path | None) -> RunDetails:
    """The manifest and records of the run in ``root`` (none for a run known by its scores only)."""
    if root is None:
        return RunDetails(None, [])
    try:
        manifest = RunManifest.load(root)
    except ResultsFileError:
        manifest = None
    return RunDetails(manifest, read_records(root / RESULTS_FILE))


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _slug(*parts: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", "-".join(parts)).strip("-")


def table_html(table: Table, css_class: str = "", heading: bool = True) -> str:
    """A Table as HTML; cells that read as numbers are right-aligned."""
    head = "".join(f"<th>{_e(h)}</th>" for h in table.headers)
    rows = []
    for row in table.rows:
        cells = "".join(f"<td class='num'>{_e(c)}</td>" if _numeric(c) else f"<td>{_e(c)}</td>" for c in row)
        rows.append(f"<tr>{cells}</tr>")
    title = f"<h3>{_e(table.title)}</h3>\n" if heading else ""
    cls = f" class='{css_class}'" if css_class else ""
    body = "".join(rows)
    return f"{title}<div class='scroll'><table{cls}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>\n"


def _numeric(cell: str) -> bool:
    return bool(re.match(r"^-?\d+(\.\d+)?( |$)", cell))


def _episodes_text(manifest: RunManifest) -> str:
    counts = [n for per_task in manifest.episodes.values() for n in per_task.values()]
    if not counts:
        return "0"
    each = f"{counts[0]} each" if len(set(counts)) == 1 else f"{min(counts)}-{max(counts)} each"
    return f"{sum(counts)} ({len(counts)} tasks, {each})"


def header_table(runs: list[RunScores], details: list[RunDetails]) -> str:
    """What was run, one row per run, and the command lines folded below."""
    headers = ["Run", "Agent", "Training budget", "Split", "Episodes", "Seed", "Invalid actions", "Commit",
               "benchmarks.yaml"]
    rows, commands = [], []
    for run, detail in zip(runs, details, strict=True):
        m = detail.manifest
        if m is None:
            rows.append([run.label, "–", run.training or "not stated"] + ["–"] * 6)
            continue
        rows.append([run.label, m.agent_ref().spec, m.training or "not stated", m.split, _episodes_text(m), str(m.seed),
                     m.invalid_action, (m.git_commit or "unknown")[:10], m.benchmarks_sha256[:10]])
        commands.append(f"{run.label}: {' '.join(m.command)}")
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>" for row in rows)
    out = f"<div class='scroll'><table id='runs'><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>"
    if commands:
        out += "<details><summary>Command lines</summary>" + "".join(f"<pre>{_e(c)}</pre>" for c in commands)
        out += "</details>"
    return out


def _heat_colour(score: float) -> str:
    """Red (0) through yellow to green (100); out-of-range normalised scores are clamped."""
    hue = 120 * min(max(score, 0.0), 100.0) / 100.0
    return f"hsl({hue:.0f},70%,78%)"


def heat_map(runs: list[RunScores], benchmark: str) -> str:
    """Task x run grid of task scores, coloured by score; errors and invalid actions in the tooltip."""
    tasks: list[str] = []
    cells: list[dict] = []
    for run in runs:
        scores = {t.task: t for s in run.benchmarks if s.benchmark == benchmark for t in s.tasks}
        tasks += [t for t in scores if t not in tasks]
        cells.append(scores)
    head = "<th>Task</th>" + "".join(f"<th>{_e(r.label)}</th>" for r in runs)
    rows = []
    for task in tasks:
        tds = []
        for scores in cells:
            t = scores.get(task)
            if t is None:
                tds.append("<td class='cell' style='background:#eee'>–</td>")
                continue
            tip = f"{t.episodes} episodes, {t.errors} errors, {t.invalid_actions} invalid actions"
            tds.append(f"<td class='cell' style='background:{_heat_colour(t.score)}' title='{_e(tip)}'>"
                       f"{t.score:.1f}</td>")
        rows.append(f"<tr><td><a href='#{_slug('task', benchmark, task)}'>{_e(task)}</a></td>{''.join(tds)}</tr>")
    return (f"<h3>Heat map: task score (%) per run</h3><div class='scroll'><table class='heatmap sortable'>"
            f"<thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table></div>")


def _outcome(record: EpisodeRecord) -> tuple[str, str]:
    if record.status != "ok":
        return "error", "error"
    return ("success", "ok") if record.success else ("failure", "failure")


def _message(record: EpisodeRecord) -> str:
    if not record.error:
        return ""
    lines = [line for line in record.error.strip().splitlines() if line.strip()]
    last = lines[-1][:MESSAGE_CHARS] if lines else ""
    return f"{_e(last)}<details><summary>traceback</summary><pre>{_e(record.error)}</pre></details>"


def outcomes_table(entries: list[tuple[str, EpisodeRecord]]) -> str:
    """Episodes of one task (run label, record): outcome, return, length, invalid actions, message."""
    headers = ["Run", "Episode", "Seed", "Outcome", "Return", "Length", "Invalid", "Attempts", "Wall s", "Message"]
    rows = []
    for label, r in entries:
        outcome, cls = _outcome(r)
        ok = r.status == "ok"
        nums = [str(r.episode), str(r.seed)]
        rest = [f"{r.episode_return:.3g}" if ok else "–", str(r.length) if ok else "–", str(r.invalid_actions),
                str(r.attempts), f"{r.wall_time_s:.2f}" if ok else "–"]
        rows.append(f"<tr><td>{_e(label)}</td>" + "".join(f"<td class='num'>{n}</td>" for n in nums)
                    + f"<td class='{cls}'>{outcome}</td>" + "".join(f"<td class='num'>{_e(c)}</td>" for c in rest)
                    + f"<td>{_message(r)}</td></tr>")
    head = "".join(f"<th>{h}</th>" for h in headers)
    return (f"<div class='scroll'><table class='outcomes sortable'><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(rows)}</tbody></table></div>")


def _summary(entries: list[tuple[str, EpisodeRecord]]) -> str:
    counts = {"success": 0, "failure": 0, "error": 0}
    for _, record in entries:
        counts[_outcome(record)[0]] += 1
    shown = [f"<span class='{cls}'>{counts[name]} {name}</span>" if counts[name] else f"0 {name}"
             for name, cls in (("success", "ok"), ("failure", "failure"), ("error", "error"))]
    return f"Episodes ({len(entries)}): {', '.join(shown)}"


def task_block(runs: list[RunScores], details: list[RunDetails], benchmark: str, task: str) -> str:
    """One task: its score per run, the first videos of each run as players, its episodes."""
    scores = []
    players = []
    entries: list[tuple[str, EpisodeRecord]] = []
    for run, detail in zip(runs, details, strict=True):
        t = next((t for s in run.benchmarks if s.benchmark == benchmark for t in s.tasks if t.task == task), None)
        if t is not None:
            scores.append(f"<span><b>{_e(run.label)}</b> {t.score:.1f}%</span>")
        videos = (run.videos or {}).get((benchmark, task), [])
        for path in videos[:VIDEOS_PER_TASK]:
            caption = f"{run.label} · {Path(path).stem}"
            players.append(f"<figure><video class='video' src='{_e(path)}' controls muted loop preload='auto'>"
                           f"</video><figcaption>{_e(caption)}</figcaption></figure>")
        players += [f"<a class='video-link' href='{_e(p)}'>{_e(run.label)} · {_e(Path(p).stem)}</a>"
                    for p in videos[VIDEOS_PER_TASK:]]
        mine = sorted((r for r in detail.records if r.benchmark == benchmark and r.task == task),
                      key=lambda r: r.episode)
        entries += [(run.label, r) for r in mine]
    parts = [f"<div class='task' id='{_slug('task', benchmark, task)}'><h4>{_e(task)}</h4>",
             f"<div class='scores'>{''.join(scores)}</div>"]
    if players:
        parts.append(f"<div class='players'>{''.join(players)}</div>")
    if entries:
        parts.append(f"<details class='episodes'><summary>{_summary(entries)}</summary>{outcomes_table(entries)}"
                     "</details>")
    parts.append("</div>")
    return "".join(parts)


def benchmark_section(runs: list[RunScores], details: list[RunDetails], key: str, tasks_table: Table) -> str:
    name = next((s.name for run in runs for s in run.benchmarks if s.benchmark == key), key)
    parts = [f"<section id='{_slug('bench', key)}'><h2>{_e(name)}</h2>"]
    if len(runs) > 1:
        parts.append(heat_map(runs, key))
    parts.append(f"<h3>{_e(tasks_table.title)}</h3>")
    parts.append(table_html(tasks_table, "sortable tasks", heading=False))
    tasks = list(dict.fromkeys(row[0] for row in tasks_table.rows))
    parts += [task_block(runs, details, key, task) for task in tasks]
    parts.append("</section>")
    return "\n".join(parts)


def html_page(runs: list[RunScores], tables: list[Table], plot_file: str | None, title: str, meta: str,
              benchmarks: list[str]) -> str:
    """The page; ``tables`` are [main, agents, one per-task table per key of ``benchmarks``]."""
    details = [load_details(run.root) for run in runs]
    main, agents, per_task = tables[0], tables[1], tables[2:]
    nav = " ".join(f"<a href='#{_slug('bench', k)}'>{_e(t.title.split(':')[0])}</a>"
                   for k, t in zip(benchmarks, per_task, strict=True))
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        f"<title>{_e(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        header_table(runs, details) if any(d.manifest for d in details) else f"<p class='meta'>{_e(meta)}</p>",
        f"<nav><a href='#summary'>Summary</a> <a href='#agents'>Agents</a> {nav}</nav>",
        f"<section id='summary'>{table_html(main, 'main')}",
    ]
    if plot_file:
        parts.append(f"<img id='plot' src='{_e(plot_file)}' alt='benchmark scores with 95% CIs'>")
    parts.append(f"</section><section id='agents'>{table_html(agents, 'agents')}</section>")
    parts += [benchmark_section(runs, details, key, table) for key, table in zip(benchmarks, per_task, strict=True)]
    parts.append(f"<script>{SORT_JS}</script></body></html>")
    return "\n".join(parts)
