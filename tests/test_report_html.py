"""The report page (``index.html``, leaderboard.html_report) of a ``compare`` of three agents: an
expert, a random agent and a weak agent whose invalid actions are counted under ``--invalid-action
noop``. The fast tests build the three run directories from hand-written records and read the
page's DOM with the standard library's HTML parser; the last one (~10 s idle) runs the three agents on BabyAI
and renders the page in headless Chromium (DOM after its scripts ran, and a screenshot)."""

from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from leaderboard.cli import main
from leaderboard.html_report import VIDEOS_PER_TASK
from leaderboard.results import EpisodeRecord, RunManifest


class Node:
    def __init__(self, tag: str, attrs: dict[str, str], parent: Node | None):
        self.tag, self.attrs, self.parent = tag, attrs, parent
        self.content: list[Node | str] = []  # text and child elements, in document order

    @property
    def children(self) -> list[Node]:
        return [c for c in self.content if isinstance(c, Node)]

    def find_all(self, tag: str, cls: str | None = None) -> list[Node]:
        found = []
        for child in self.children:
            if child.tag == tag and (cls is None or cls in child.attrs.get("class", "").split()):
                found.append(child)
            found += child.find_all(tag, cls)
        return found

    def all_text(self) -> str:
        return "".join(c if isinstance(c, str) else c.all_text() for c in self.content)


class Tree(HTMLParser):
    VOID = {"meta", "img", "br", "hr", "input", "link", "source"}

    def __init__(self, text: str):
        super().__init__()
        self.root = self.node = Node("root", {}, None)
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        node = Node(tag, {k: v or "" for k, v in attrs}, self.node)
        self.node.content.append(node)
        if tag not in self.VOID:
            self.node = node

    def handle_endtag(self, tag):
        node = self.node
        while node is not None and node.tag != tag:
            node = node.parent
        assert node is not None, f"</{tag}> closes nothing"
        self.node = node.parent

    def handle_data(self, data):
        self.node.content.append(data)


def rows(table: Node) -> list[list[str]]:
    return [[td.all_text().strip() for td in tr.find_all("td")] for tr in table.find_all("tr") if tr.find_all("td")]


def write_run(root: Path, agent: str, records: list[EpisodeRecord], invalid_action: str = "raise") -> Path:
    """A run directory as ``gea-leaderboard run`` leaves it: manifest, JSONL, the videos named."""
    from gea_envs import load_benchmarks

    root.mkdir(parents=True)
    benchmarks = load_benchmarks()
    counts = {t: sum(r.task == t for r in records) for t in dict.fromkeys(r.task for r in records)}
    RunManifest(agent=agent, seed=3, split="test", episodes={"babyai": counts},
                benchmarks_file=str(benchmarks.path), benchmarks_sha256=benchmarks.sha256,
                git_commit="0123456789abcdef",
                command=["gea-leaderboard", "run", "--agent", agent], training=f"budget of {agent}",
                invalid_action=invalid_action).save(root)  # type: ignore[arg-type]
    for record in records:
        if record.video:
            (root / record.video).parent.mkdir(parents=True, exist_ok=True)
            (root / record.video).write_bytes(b"not decoded by the DOM test")
    (root / "episodes.jsonl").write_text("".join(r.to_json() + "\n" for r in records))
    return root


def episode(task: str, index: int, success: bool, *, error: str | None = None, invalid: int = 0,
            video: bool = False) -> EpisodeRecord:
    rel = f"videos/babyai/{task}/episode{index:04d}.mp4" if video else None
    return EpisodeRecord(benchmark="babyai", task=task, split="test", episode=index, seed=100 + index,
                         status="error" if error else "ok", success=success, episode_return=float(success),
                         length=0 if error else 7, invalid_actions=invalid, wall_time_s=0.01,
                         error=error, attempts=2 if error else 1, video=rel)


@pytest.fixture(scope="module")
def compare_page(tmp_path_factory) -> tuple[Path, Node]:
    tmp = tmp_path_factory.mktemp("report")
    # Unequal episode counts per task: the CIs come from the numpy bootstrap, so the test does
    # not spend seconds importing rliable.
    expert = [episode(t, i, True, video=True) for t, n in (("GoToRedBall", 4), ("GoToObj", 3)) for i in range(n)]
    crash = "Traceback (most recent call last):\n  ...\nRuntimeError: sim broke"
    random = [episode("GoToRedBall", 0, True), episode("GoToRedBall", 1, False), episode("GoToObj", 0, False),
              episode("GoToObj", 1, False), episode("GoToObj", 2, False, error=crash)]
    weak = [episode(t, i, False, invalid=64) for t, n in (("GoToRedBall", 2), ("GoToObj", 3)) for i in range(n)]
    runs = [write_run(tmp / "expert", "expert", expert), write_run(tmp / "random", "random", random),
            write_run(tmp / "weak", "fixture_agents:EveryOtherInvalid", weak, "noop")]
    out = tmp / "cmp"
    assert main(["compare", *map(str, runs), "--out", str(out)]) == 0
    return out, Tree((out / "index.html").read_text()).root


def test_header_table_states_what_was_run(compare_page):
    _, page = compare_page
    table = next(t for t in page.find_all("table") if t.attrs.get("id") == "runs")
    headers = [th.all_text() for th in table.find_all("th")]
    assert headers == ["Run", "Agent", "Training budget", "Split", "Episodes", "Seed", "Invalid actions", "Commit",
                       "benchmarks.yaml"]
    body = rows(table)
    assert [r[1:8] for r in body] == [
        ["expert", "budget of expert", "test", "7 (2 tasks, 3-4 each)", "3", "raise", "0123456789"],
        ["random", "budget of random", "test", "5 (2 tasks, 2-3 each)", "3", "raise", "0123456789"],
        ["fixture_agents:EveryOtherInvalid", "budget of fixture_agents:EveryOtherInvalid", "test",
         "5 (2 tasks, 2-3 each)", "3", "noop", "0123456789"]]


def test_heat_map_has_a_cell_per_task_and_agent_coloured_by_score(compare_page):
    _, page = compare_page
    (heat,) = page.find_all("table", "heatmap")
    assert [th.all_text() for th in heat.find_all("th")][1:] == [r[0] for r in rows(
        next(t for t in page.find_all("table") if t.attrs.get("id") == "runs"))]
    cells = {r[0]: r[1:] for r in rows(heat)}
    assert cells == {"GoToRedBall": ["100.0", "50.0", "0.0"], "GoToObj": ["100.0", "0.0", "0.0"]}
    colours = [td.attrs["style"] for td in heat.find_all("td", "cell")]
    assert colours[0] == "background:hsl(120,70%,78%)" and colours[1] == "background:hsl(60,70%,78%)"
    assert colours[2] == "background:hsl(0,70%,78%)"


def test_per_task_table_is_sortable_and_the_page_carries_its_script(compare_page):
    _, page = compare_page
    (tasks,) = page.find_all("table", "tasks")
    assert "sortable" in tasks.attrs["class"].split()
    assert rows(tasks) == [["GoToRedBall", "100.0 [100.0, 100.0]", "50.0 [0.0, 100.0]",
                            "0.0 [0.0, 0.0] (128 invalid)", "97.0"],
                           ["GoToObj", "100.0 [100.0, 100.0]", "0.0 [0.0, 0.0] (1 err)", "0.0 [0.0, 0.0] (192 invalid)",
                            "100.0"]]
    script = page.find_all("script")[-1].all_text()
    assert "table.sortable" in script and "addEventListener('click'" in script
    assert not [n for n in page.find_all("script") + page.find_all("link") + page.find_all("img")
                if n.attrs.get("src", n.attrs.get("href", "")).startswith(("http:", "https:", "//"))], "no network"


def test_videos_are_players_beside_their_task_first_k_then_links(compare_page):
    out, page = compare_page
    blocks = {b.find_all("h4")[0].all_text(): b for b in page.find_all("div", "task")}
    assert list(blocks) == ["GoToRedBall", "GoToObj"]
    for task, block in blocks.items():
        players = block.find_all("video")
        assert len(players) == VIDEOS_PER_TASK
        assert all(f"/{task}/" in p.attrs["src"] and (out / p.attrs["src"]).is_file() for p in players)
        assert all("controls" in p.attrs for p in players)
    assert len(blocks["GoToRedBall"].find_all("a", "video-link")) == 4 - VIDEOS_PER_TASK
    assert not blocks["GoToObj"].find_all("a", "video-link")


def test_episode_outcomes_are_browsable_per_task_with_error_messages(compare_page):
    _, page = compare_page
    block = next(b for b in page.find_all("div", "task") if b.find_all("h4")[0].all_text() == "GoToObj")
    (details,) = block.find_all("details", "episodes")
    summary = details.find_all("summary")[0].all_text()
    assert summary == "Episodes (9): 3 success, 5 failure, 1 error"
    table = details.find_all("table", "outcomes")[0]
    outcomes = [(r[0], r[1], r[3], r[6]) for r in rows(table)]
    weak = "fixture_agents:EveryOtherInvalid"
    assert outcomes == [("expert", "0", "success", "0"), ("expert", "1", "success", "0"),
                        ("expert", "2", "success", "0"), ("random", "0", "failure", "0"),
                        ("random", "1", "failure", "0"), ("random", "2", "error", "0"),
                        (weak, "0", "failure", "64"), (weak, "1", "failure", "64"), (weak, "2", "failure", "64")]
    error_row = next(r for r in rows(table) if r[3] == "error")
    assert error_row[-1].startswith("RuntimeError: sim broke")  # the last line, the traceback folds out


# -- rendered in Chromium ----------------------------------------------------------------------
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
                  "--disable-quic", "--hide-scrollbars", "--mute-audio"]
# Run in the page after its own script: waits for every player's metadata (or error), clicks the
# per-task table's score header twice, and writes what it saw as JSON into <pre id="probe">.
PROBE = """<script>
window.addEventListener('load', function () {
  var videos = Array.prototype.slice.call(document.querySelectorAll('video'));
  var waits = videos.map(function (v) { return new Promise(function (done) {
    if (v.readyState >= 1) return done();
    v.addEventListener('loadedmetadata', done); v.addEventListener('error', done); v.load(); }); });
  Promise.all(waits).then(function () {
    var table = document.querySelector('table.tasks'), th = table.querySelectorAll('th')[2];
    function column() { return Array.prototype.map.call(table.tBodies[0].rows, function (r) {
      return r.cells[2].textContent; }); }
    var before = column(); th.click(); var asc = column(); th.click(); var desc = column();
    var heat = document.querySelectorAll('table.heatmap td.cell');
    var out = {width: document.documentElement.scrollWidth,
      videos: videos.map(function (v) { return [v.readyState, v.videoWidth, v.duration]; }),
      heat: Array.prototype.map.call(heat, function (td) { return getComputedStyle(td).backgroundColor; }),
      tables: document.querySelectorAll('table').length, before: before, asc: asc, desc: desc,
      plot: document.getElementById('plot').naturalWidth};
    var pre = document.createElement('pre'); pre.id = 'probe'; pre.textContent = JSON.stringify(out);
    document.body.appendChild(pre);
  });
});
</script>"""


def chromium(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    assert binary, "Chromium is needed for this test: make system-deps (Debian package 'chromium')"
    return subprocess.run([binary, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *args],
                          capture_output=True, text=True, timeout=180)


def test_compare_report_of_three_agents_renders_in_chromium(tmp_path):
    env_args = ["--benchmarks", "babyai", "--tasks", "GoToRedBall,GoToObj", "--episodes", "2", "--seed", "1",
                "--video-episodes", "2", "--no-progress"]
    # fixture_agents is found as a user's own module beside them (tests/ is on sys.path, and a
    # spawned worker gets the same sys.path).
    for name, agent, extra in (("expert", "expert", []), ("random", "random", []),
                               ("weak", "fixture_agents:EveryOtherInvalid", ["--invalid-action", "noop"])):
        assert main(["run", "--agent", agent, *env_args, *extra, "--out", str(tmp_path / name)]) == 0
    weak = [json.loads(line) for line in (tmp_path / "weak" / "episodes.jsonl").read_text().splitlines()]
    assert all(r["status"] == "ok" and r["invalid_actions"] > 0 for r in weak), "the weak agent is scored"
    out = tmp_path / "cmp"
    assert main(["compare", str(tmp_path / "expert"), str(tmp_path / "random"), str(tmp_path / "weak"),
                 "--out", str(out)]) == 0

    probe = out / "probe.html"
    probe.write_text((out / "index.html").read_text().replace("</body>", PROBE + "</body>"))
    dom = chromium(tmp_path, "--window-size=1300,900", "--virtual-time-budget=10000", "--dump-dom",
                   probe.as_uri()).stdout
    seen = json.loads(Tree(dom).root.find_all("pre")[-1].all_text())
    assert seen["width"] <= 1300, "readable at 1300 px: no horizontal scrolling"
    assert seen["plot"] > 100, "the bar plot loaded"
    assert len(seen["videos"]) == 3 * 2 * 2  # agents x tasks x --video-episodes
    assert all(state >= 1 and width > 0 and duration > 0 for state, width, duration in seen["videos"]), seen["videos"]
    assert len(seen["heat"]) == 2 * 3 and len(set(seen["heat"])) >= 2, "the heat map is coloured by score"
    assert seen["tables"] >= 5
    # The random agent's column (GoToRedBall 50.0, GoToObj 0.0 with these seeds, as the run printed),
    # each cell its score and then its CI: rows sort by the score.
    assert seen["asc"] == sorted(seen["before"], key=lambda cell: float(cell.split()[0])) != seen["before"], \
        "a click sorts the rows"
    assert seen["desc"] == seen["asc"][::-1], "a second click reverses the order"

    shot = tmp_path / "shot.png"
    chromium(tmp_path, "--window-size=1300,2400", "--virtual-time-budget=10000", f"--screenshot={shot}",
             (out / "index.html").as_uri())
    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("RGB"))
    assert pixels.shape[1] == 1300
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200, "the screenshot is not blank"
    for rgb in ((159, 239, 159), (239, 159, 159)):  # the heat map's 100% and 0% cells
        close = np.abs(pixels.astype(int) - rgb).max(axis=-1) <= 3
        assert close.sum() > 500, f"no heat map cell of colour {rgb} in the screenshot"
