"""``benchmarks.yaml``: the single source of truth for benchmarks, tasks, splits and references.

The file maps onto the dataclasses below and is validated on load; every error names the key
path of the bad value (``benchmarks.babyai.splits.test: ...``). Tools take another file with
``--benchmarks-file``; :func:`gea_envs.register_benchmarks` makes it the active one.

Other installed packages add benchmarks through the ``gea_suite.benchmarks`` entry-point group:
``NAME = "package:path/in/package.yaml"`` names a YAML fragment shipped in ``package`` (the same
schema as this file; its blocks' ``entry_point`` names the package's domain module). Every
fragment is loaded beside the main file, whichever that is; a benchmark key, benchmark name or
suite name that is defined twice is an error naming both sources.
"""

from __future__ import annotations

import difflib
import functools
import hashlib
import importlib.resources
import sys
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from gea_envs.core import SeedRange

# Package data (pyproject), so an installed wheel finds it outside the checkout.
DEFAULT_PATH = Path(__file__).resolve().parent / "benchmarks.yaml"
SCORE_KINDS = ("success", "normalized")
NORMALIZER_KINDS = ("minmax", "abs_human")
BENCHMARKS_GROUP = "gea_suite.benchmarks"  # entry points of YAML fragments in other packages


class BenchmarksConfigError(ValueError):
    """``benchmarks.yaml`` is malformed; the message names the file and the key path."""


def suggest(name: str, known: list[str] | tuple[str, ...]) -> str:
    """`` Did you mean: 'x'?`` for the close matches of ``name`` among ``known`` (or '')."""
    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.5)
    return f" Did you mean: {', '.join(repr(c) for c in close)}?" if close else ""


@dataclass(frozen=True)
class PriorWork:
    score: float
    method: str
    kind: str  # "specialist" | "generalist"
    source: str
    comparable: bool = True  # False where the paper greys it out (extra inputs, other protocol)


@dataclass(frozen=True)
class TaskConfig:
    name: str
    paper_score: float | None = None
    random_score: float | None = None  # normaliser constants, where the benchmark has them
    reference_score: float | None = None


@dataclass(frozen=True)
class BenchmarkConfig:
    key: str
    name: str
    entry_point: str
    extra: str
    category: str
    generalisation: str
    render_size: int
    episodes: int
    splits: dict[str, SeedRange]
    tasks: dict[str, TaskConfig]
    max_steps: int | None = None
    score: str = "success"
    normalizer: str | None = None
    normalizer_source: str | None = None
    paper_score: float | None = None
    paper_num_tasks: str | None = None
    prior_work: tuple[PriorWork, ...] = ()

    def env_id(self, task: str) -> str:
        self.task(task)
        return f"gea/{self.name}-{task}-v0"

    def task(self, task: str) -> TaskConfig:
        if task not in self.tasks:
            raise KeyError(f"unknown task {task!r} of benchmark {self.key!r}.{suggest(task, list(self.tasks))}")
        return self.tasks[task]

    def check_split(self, split: str) -> None:
        if split not in self.splits:
            raise KeyError(
                f"unknown split {split!r} of benchmark {self.key!r}; known: {sorted(self.splits)}."
                f"{suggest(split, list(self.splits))}"
            )


@dataclass(frozen=True)
class SuiteConfig:
    name: str
    description: str
    split: str
    episodes: int | None  # None: each benchmark's own protocol count
    tasks: dict[str, tuple[str, ...]]


@dataclass(frozen=True)
class BenchmarksFile:
    path: Path
    sha256: str
    benchmarks: dict[str, BenchmarkConfig]
    suites: dict[str, SuiteConfig] = field(default_factory=dict)
    # Benchmark key / suite name -> where it is defined: the main file, or a plugin's fragment
    # ("plugin 'NAME' (distribution): PATH"). Empty for a file parsed alone.
    sources: dict[str, str] = field(default_factory=dict)
    plugins: tuple[str, ...] = ()  # the gea_suite.benchmarks entry points merged in

    def benchmark(self, key: str) -> BenchmarkConfig:
        if key not in self.benchmarks:
            raise KeyError(
                f"unknown benchmark {key!r}; known: {sorted(self.benchmarks)}.{suggest(key, list(self.benchmarks))}"
            )
        return self.benchmarks[key]

    def suite(self, name: str) -> SuiteConfig:
        if name not in self.suites:
            raise KeyError(f"unknown suite {name!r}; known: {sorted(self.suites)}.{suggest(name, list(self.suites))}")
        return self.suites[name]


ROOT = "<top level>"


class _Node:
    """A YAML value plus its key path, so that every type error says where it is."""

    def __init__(self, value: Any, path: str, file: Path):
        self.value, self.path, self.file = value, path, file

    def fail(self, message: str) -> BenchmarksConfigError:
        return BenchmarksConfigError(f"{self.file}: {self.path}: {message}")

    def child(self, key: str, required: bool = True, default: Any = None) -> _Node:
        mapping = self.mapping()
        if key not in mapping:
            if required:
                raise self.fail(f"missing required key {key!r}")
            return _Node(default, self._join(key), self.file)
        return _Node(mapping[key], self._join(key), self.file)

    def _join(self, key: object) -> str:
        return f"{self.path}.{key}" if self.path != ROOT else str(key)

    def mapping(self) -> dict[str, Any]:
        if not isinstance(self.value, dict):
            raise self.fail(f"expected a mapping, got {type(self.value).__name__}")
        return self.value

    def items(self) -> list[tuple[str, _Node]]:
        return [(str(k), _Node(v, self._join(k), self.file)) for k, v in self.mapping().items()]

    def only_keys(self, allowed: set[str]) -> None:
        unknown = set(self.mapping()) - allowed
        if unknown:
            bad = sorted(unknown)[0]
            raise self.fail(f"unknown key {bad!r}; allowed: {sorted(allowed)}.{suggest(bad, sorted(allowed))}")

    def string(self) -> str:
        if not isinstance(self.value, str) or not self.value:
            raise self.fail(f"expected a non-empty string, got {self.value!r}")
        return self.value

    def optional_string(self) -> str | None:
        return None if self.value is None else self.string()

    def integer(self, minimum: int = 0) -> int:
        if not isinstance(self.value, int) or isinstance(self.value, bool) or self.value < minimum:
            raise self.fail(f"expected an integer >= {minimum}, got {self.value!r}")
        return self.value

    def optional_integer(self, minimum: int = 0) -> int | None:
        return None if self.value is None else self.integer(minimum)

    def number(self) -> float | None:
        if self.value is None:
            return None
        if not isinstance(self.value, (int, float)) or isinstance(self.value, bool):
            raise self.fail(f"expected a number, got {self.value!r}")
        return float(self.value)

    def choice(self, options: tuple[str, ...]) -> str:
        if self.value not in options:
            raise self.fail(f"expected one of {list(options)}, got {self.value!r}")
        return self.value

    def seed_range(self) -> SeedRange:
        v = self.value
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) for x in v)):
            raise self.fail(f"expected a seed range [start, stop] of two integers, got {v!r}")
        try:
            return SeedRange(v[0], v[1])
        except ValueError as err:
            raise self.fail(str(err)) from err


_BENCHMARK_KEYS = {
    "name", "entry_point", "extra", "category", "generalisation", "render_size", "episodes",
    "splits", "tasks", "max_steps", "score", "normalizer", "normalizer_source", "paper",
}


def _parse_benchmark(key: str, node: _Node) -> BenchmarkConfig:
    node.only_keys(_BENCHMARK_KEYS)
    splits = {name: split.seed_range() for name, split in node.child("splits").items()}
    if not splits:
        raise node.child("splits").fail("declare at least one split")
    names = sorted(splits)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if splits[a].overlaps(splits[b]):
                raise node.child("splits").fail(f"seed ranges of {a!r} and {b!r} overlap; splits must be disjoint")
    tasks: dict[str, TaskConfig] = {}
    for name, task in node.child("tasks").items():
        task_data = task.value if task.value is not None else {}
        task = _Node(task_data, task.path, task.file)
        task.only_keys({"paper", "random", "reference"})
        tasks[name] = TaskConfig(
            name=name,
            paper_score=task.child("paper", False).number(),
            random_score=task.child("random", False).number(),
            reference_score=task.child("reference", False).number(),
        )
    if not tasks:
        raise node.child("tasks").fail("declare at least one task")
    paper = _Node(node.child("paper", False, {}).value or {}, f"{node.path}.paper", node.file)
    paper.only_keys({"gea", "num_tasks", "prior_work"})
    prior = []
    for i, item in enumerate(paper.child("prior_work", False, []).value or []):
        p = _Node(item, f"{paper.path}.prior_work[{i}]", node.file)
        p.only_keys({"score", "method", "kind", "source", "comparable"})
        score = p.child("score").number()
        if score is None:
            raise p.child("score").fail("expected a number, got None")
        prior.append(
            PriorWork(
                score=score,
                method=p.child("method").string(),
                kind=p.child("kind").choice(("specialist", "generalist")),
                source=p.child("source").string(),
                comparable=bool(p.child("comparable", False, True).value),
            )
        )
    normalizer = node.child("normalizer", False).value
    if normalizer is not None:
        node.child("normalizer").choice(NORMALIZER_KINDS)
        for name, task in tasks.items():
            if task.random_score is None or task.reference_score is None:
                raise node.child("tasks").child(name).fail(
                    "a normalized benchmark needs 'random' and 'reference' per task"
                )
            if task.reference_score == task.random_score:  # fail here, not with a ZeroDivisionError when scored
                raise node.child("tasks").child(name).fail(
                    f"'reference' equals 'random' ({task.random_score:g}): the normaliser divides by "
                    "reference - random; give the expert (minmax) or human (abs_human) score as 'reference'"
                )
    num_tasks = paper.child("num_tasks", False).value
    return BenchmarkConfig(
        key=key,
        name=node.child("name").string(),
        entry_point=node.child("entry_point").string(),
        extra=node.child("extra").string(),
        category=node.child("category").string(),
        generalisation=node.child("generalisation").string(),
        render_size=node.child("render_size").integer(minimum=8),
        episodes=node.child("episodes").integer(minimum=1),
        splits=splits,
        tasks=tasks,
        max_steps=node.child("max_steps", False).optional_integer(minimum=1),
        score=node.child("score", False, "success").choice(SCORE_KINDS),
        normalizer=normalizer,
        normalizer_source=node.child("normalizer_source", False).optional_string(),
        paper_score=paper.child("gea", False).number(),
        paper_num_tasks=None if num_tasks is None else str(num_tasks),
        prior_work=tuple(prior),
    )


def _parse_suite(name: str, node: _Node, benchmarks: dict[str, BenchmarkConfig]) -> SuiteConfig:
    node.only_keys({"description", "split", "episodes", "benchmarks"})
    split = node.child("split", False, "test").string()
    tasks: dict[str, tuple[str, ...]] = {}
    for key, task_list in node.child("benchmarks").items():
        if key not in benchmarks:
            raise task_list.fail(f"unknown benchmark {key!r}.{suggest(key, list(benchmarks))}")
        bench = benchmarks[key]
        if split not in bench.splits:
            raise node.child("split", False).fail(f"benchmark {key!r} has no split {split!r}")
        if task_list.value == "all":
            tasks[key] = tuple(bench.tasks)
            continue
        if not isinstance(task_list.value, list) or not task_list.value:
            raise task_list.fail(f"expected a list of task names or 'all', got {task_list.value!r}")
        for task in task_list.value:
            if task not in bench.tasks:
                raise task_list.fail(f"unknown task {task!r} of {key!r}.{suggest(str(task), list(bench.tasks))}")
        tasks[key] = tuple(task_list.value)
    return SuiteConfig(
        name=name,
        description=node.child("description").string(),
        split=split,
        episodes=node.child("episodes", False).optional_integer(minimum=1),
        tasks=tasks,
    )


def parse_benchmarks(text: str, path: Path, known: dict[str, BenchmarkConfig] | None = None) -> BenchmarksFile:
    """Parse and validate the text of a benchmarks file; errors name ``path`` and the key path.
    Its suites may also name the benchmarks in ``known`` (those of the main file, for a fragment)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise BenchmarksConfigError(f"{path}: not valid YAML: {err}") from err
    root = _Node(data, ROOT, path)
    root.only_keys({"version", "benchmarks", "suites"})
    if root.child("version").value != 1:
        raise root.child("version").fail(f"unsupported version {root.child('version').value!r}; expected 1")
    benchmarks = {key: _parse_benchmark(key, node) for key, node in root.child("benchmarks").items()}
    seen: dict[str, str] = {}
    for key, bench in benchmarks.items():
        if bench.name in seen:
            raise root.child("benchmarks").child(key).fail(
                f"name {bench.name!r} is already used by {seen[bench.name]!r}"
            )
        seen[bench.name] = key
    suites = {
        name: _parse_suite(name, node, {**(known or {}), **benchmarks})
        for name, node in root.child("suites", False, {}).items()
    } if root.child("suites", False).value else {}
    return BenchmarksFile(
        path=path, sha256=hashlib.sha256(text.encode()).hexdigest(), benchmarks=benchmarks, suites=suites
    )


def load_benchmarks(path: str | Path | None = None, plugins: bool = True) -> BenchmarksFile:
    """Load and validate a benchmarks file (``path``, else the packaged ``gea_envs/benchmarks.yaml``)
    with the fragments of every installed ``gea_suite.benchmarks`` plugin (unless ``plugins=False``)."""
    fragments = _plugin_fragments(tuple(sys.path)) if plugins else ()
    return _load_cached(Path(path).resolve() if path is not None else DEFAULT_PATH, fragments)


@dataclass(frozen=True)
class Fragment:
    """A plugin's YAML fragment: its entry point's name and distribution, its file and text."""

    name: str
    distribution: str
    path: Path
    text: str

    @property
    def source(self) -> str:
        return f"plugin {self.name!r} ({self.distribution}): {self.path}"


@functools.lru_cache(maxsize=8)
def _plugin_fragments(search_path: tuple[str, ...]) -> tuple[Fragment, ...]:
    """The fragments of the ``gea_suite.benchmarks`` entry points on ``search_path`` (a cache key:
    a process that extends sys.path sees the plugins there), in name order."""
    found: dict[str, tuple[str, metadata.EntryPoint]] = {}
    for dist in metadata.distributions(path=list(search_path)):
        for ep in dist.entry_points:
            if ep.group == BENCHMARKS_GROUP:
                found.setdefault(ep.name, (dist.metadata["Name"] or "?", ep))  # first on sys.path wins
    return tuple(_read_fragment(name, dist, ep.value) for name, (dist, ep) in sorted(found.items()))


def _read_fragment(name: str, distribution: str, value: str) -> Fragment:
    package, sep, resource = (part.strip() for part in value.partition(":"))
    where = f"entry point {name} = {value!r} of {distribution} (group {BENCHMARKS_GROUP})"
    if not sep or not package or not resource:
        raise BenchmarksConfigError(f"{where}: expected 'package:path/to/fragment.yaml'")
    try:
        file = importlib.resources.files(package).joinpath(resource)
        text = file.read_text()
    except ModuleNotFoundError as err:
        raise BenchmarksConfigError(f"{where}: package {package!r} cannot be imported ({err})") from err
    except OSError as err:
        raise BenchmarksConfigError(f"{where}: {resource!r} is not in package {package!r} ({err})") from err
    return Fragment(name, distribution, Path(str(file)), text)


@functools.lru_cache(maxsize=8)
def _load_cached(path: Path, fragments: tuple[Fragment, ...] = ()) -> BenchmarksFile:
    if not path.is_file():
        raise BenchmarksConfigError(f"{path}: benchmarks file not found (give an existing file to --benchmarks-file)")
    main = parse_benchmarks(path.read_text(), path)
    if not fragments:
        return main
    return merge_fragments(main, fragments)


def merge_fragments(main: BenchmarksFile, fragments: tuple[Fragment, ...]) -> BenchmarksFile:
    """``main`` with every fragment's benchmarks and suites; a key, name or suite defined twice is
    a :class:`BenchmarksConfigError` naming both places. The sha256 covers every text merged (a
    run's resume identity changes with a plugin's fragment)."""
    benchmarks, suites = dict(main.benchmarks), dict(main.suites)
    sources = {key: str(main.path) for key in [*benchmarks, *(f"suite {s}" for s in suites)]}
    digest = hashlib.sha256(main.sha256.encode())
    for fragment in fragments:
        part = parse_benchmarks(fragment.text, fragment.path, known=benchmarks)
        names = {b.name: key for key, b in benchmarks.items()}
        for key, bench in part.benchmarks.items():
            if key in benchmarks:
                raise BenchmarksConfigError(f"{fragment.source}: benchmark {key!r} is already defined by "
                                            f"{sources[key]}; rename it in one of them")
            if bench.name in names:
                raise BenchmarksConfigError(f"{fragment.source}: benchmark {key!r} has the name {bench.name!r} of "
                                            f"{names[bench.name]!r} ({sources[names[bench.name]]}): ids would clash")
            benchmarks[key], sources[key] = bench, fragment.source
        for name, suite in part.suites.items():
            if name in suites:
                raise BenchmarksConfigError(f"{fragment.source}: suite {name!r} is already defined by "
                                            f"{sources[f'suite {name}']}")
            suites[name], sources[f"suite {name}"] = suite, fragment.source
        digest.update(f"\0{fragment.name}\0{part.sha256}".encode())
    return BenchmarksFile(path=main.path, sha256=digest.hexdigest(), benchmarks=benchmarks, suites=suites,
                          sources=sources, plugins=tuple(f.name for f in fragments))
