"""Per-episode results (JSONL, append-and-flush) and the run manifest.

``episodes.jsonl`` gets one line per finished episode, written with a single ``write`` plus
``flush`` and ``fsync``: after a ``kill -9`` at most the last line is half-written, and it is
dropped when the run resumes. ``manifest.json`` records what produced the results.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gea_api.agent_args import format_args
from gea_api.agents import AgentRef, UnknownAgentError, resolve_agent
from gea_api.provenance import identity_changes
from gea_envs.core import InvalidActionMode

RESULTS_FILE = "episodes.jsonl"
RETRIED_ERRORS_FILE = "retried-errors.jsonl"  # error records replaced by a --retry-errors resume
MANIFEST_FILE = "manifest.json"


class ResultsFileError(ValueError):
    """A results file or output directory cannot be used; the message says which and why."""


@dataclass(frozen=True)
class EpisodeKey:
    benchmark: str
    task: str
    split: str
    episode: int


@dataclass
class EpisodeRecord:
    benchmark: str
    task: str
    split: str
    episode: int
    seed: int
    status: str  # "ok" | "error"
    success: bool = False
    episode_return: float = 0.0
    length: int = 0
    normalized_score: float = 0.0
    invalid_actions: int = 0
    wall_time_s: float = 0.0
    sim_seed: int | None = None
    instruction: str = ""
    attempts: int = 1
    error: str | None = None
    video: str | None = None
    # How an "ok" episode ended: "success", "time_limit" (truncated), the env's ``info["failure"]``
    # where it names one (Home: "wrong_pick", "collisions", ...), else "terminated". None: an error,
    # or a record written before this field existed.
    end: str | None = None

    @property
    def key(self) -> EpisodeKey:
        return EpisodeKey(self.benchmark, self.task, self.split, self.episode)

    def to_json(self) -> str:
        data = asdict(self)
        data["return"] = data.pop("episode_return")
        return json.dumps(data, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeRecord:
        data = dict(data)
        data["episode_return"] = data.pop("return")
        return cls(**data)


def read_records(path: Path, repair: bool = False) -> list[EpisodeRecord]:
    """Read a results file. A half-written last line (no newline) is ignored, or cut off when
    ``repair``; any other malformed line is a :class:`ResultsFileError` naming its line number."""
    if not path.exists():
        return []
    raw = path.read_bytes()
    complete_end = raw.rfind(b"\n") + 1
    if repair and complete_end < len(raw):
        with path.open("r+b") as handle:
            handle.truncate(complete_end)
    records = []
    for number, line in enumerate(raw[:complete_end].decode("utf-8", errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            records.append(EpisodeRecord.from_dict(json.loads(line)))
        except (json.JSONDecodeError, TypeError, KeyError) as err:
            raise ResultsFileError(f"{path}:{number}: malformed episode record ({err}): {line[:120]!r}") from err
    return records


class ResultsWriter:
    """Appends episode records durably; knows which episodes are already done.

    An episode recorded as an ``error`` counts as done, so a resume does not retry it (its
    failure is part of the result) unless ``retry_errors``: then its error records move to
    ``retried-errors.jsonl`` beside the results file and the episodes run again.
    """

    def __init__(self, path: Path, retry_errors: bool = False):
        self.path = path
        records = read_records(path, repair=True)
        if retry_errors and any(r.status == "error" for r in records):
            records = self._set_aside_errors(records)
        self.done: dict[EpisodeKey, EpisodeRecord] = {r.key: r for r in records}
        self._handle = path.open("a", encoding="utf-8")

    def _set_aside_errors(self, records: list[EpisodeRecord]) -> list[EpisodeRecord]:
        errors = [r for r in records if r.status == "error"]
        kept = [r for r in records if r.status != "error"]
        # The error lines are kept (appended) before the results file loses them, and the new
        # results file replaces the old in one rename: a kill in between loses no record.
        with (self.path.parent / RETRIED_ERRORS_FILE).open("a", encoding="utf-8") as handle:
            handle.write("".join(r.to_json() + "\n" for r in errors))
            handle.flush()
            os.fsync(handle.fileno())
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        with tmp.open("w", encoding="utf-8") as handle:
            handle.write("".join(r.to_json() + "\n" for r in kept))
            handle.flush()
            os.fsync(handle.fileno())
        tmp.replace(self.path)
        return kept

    @property
    def errors(self) -> int:
        """Episodes recorded as errors (not retried by a resume without ``retry_errors``)."""
        return sum(r.status == "error" for r in self.done.values())

    def write(self, record: EpisodeRecord) -> None:
        if record.key in self.done:
            raise ResultsFileError(f"episode {record.key} is already recorded in {self.path}")
        self._handle.write(record.to_json() + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())
        self.done[record.key] = record

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class RunManifest:
    agent: str
    seed: int
    split: str
    episodes: dict[str, dict[str, int]]  # benchmark -> task -> number of episodes
    benchmarks_file: str
    benchmarks_sha256: str
    command: list[str] = field(default_factory=lambda: list(sys.argv))
    git_commit: str | None = None  # git_commit, packages, python: gea_api.provenance.provenance()
    packages: dict[str, str] = field(default_factory=dict)
    python: str = field(default_factory=platform.python_version)
    label: str | None = None
    max_steps: int | None = None
    training: str | None = None  # the agent's training budget in words (agents.describe_agent)
    # --invalid-action. A manifest written before the option existed has none: those runs raised.
    invalid_action: InvalidActionMode = "raise"
    # The agent resolved (gea_api.agents.resolve_agent): its name and its options (--agent-args and
    # the old spelling's, typed, defaults left out). None in manifests written before they existed.
    agent_name: str | None = None
    agent_args: dict[str, Any] | None = None
    privileged: bool | None = None  # the agent declares that it reads the live simulator

    def agent_ref(self) -> AgentRef:
        """The agent as resolved; an older manifest's agent spec is resolved now (as typed, if it
        names an agent that no longer resolves)."""
        if self.agent_name is not None:
            return AgentRef(self.agent_name, dict(self.agent_args or {}))
        try:
            return resolve_agent(self.agent)
        except UnknownAgentError:
            return AgentRef(self.agent)

    def display_label(self) -> str:
        """The run's name in tables: its --label, else its agent spec (with the --agent-args it got),
        marked "(privileged)" where the agent reads the simulator."""
        label = self.label
        if not label:
            ref = self.agent_ref()
            label = f"{self.agent} ({format_args(ref.args)})" if self.agent == ref.name and ref.args else self.agent
        return f"{label} (privileged)" if self.privileged else label

    def identity(self) -> dict[str, Any]:
        """What must match for a resumed run to be the same run: everything that changes which
        episodes run or how they score. The agent spec, the run seed (episode seeds derive from
        it) with its options, the split, the time limit, the benchmarks file's sha256 (seed ranges, tasks,
        time limits and normaliser constants live there) and the invalid-action mode (under
        "raise" an invalid action makes an error record, under "noop" a scored step). Workers,
        batch size, executor and videos do not change episodes (tested); more tasks or episodes
        extend a run."""
        return {"agent": self.agent_ref().spec, "seed": self.seed, "split": self.split, "max_steps": self.max_steps,
                "benchmarks_sha256": self.benchmarks_sha256, "invalid_action": self.invalid_action}

    def check_resumes(self, previous: RunManifest, out_dir: Path) -> None:
        """Raise :class:`ResultsFileError` naming each difference if ``previous`` (the manifest
        in ``out_dir``) is another run than this one."""
        changes = identity_changes(previous.identity(), self.identity())
        def shown(key: str, value: Any) -> str:
            return repr(value[:12]) if key == "benchmarks_sha256" and isinstance(value, str) else repr(value)

        changed = [f"{c.key} {shown(c.key, c.recorded)} -> {shown(c.key, c.asked)}" for c in changes]
        if not changed:
            return
        hint = ""
        if any(c.key == "benchmarks_sha256" for c in changes):
            hint = f" (the run used {previous.benchmarks_file}; that file has changed since, or another file is used)"
        raise ResultsFileError(
            f"{out_dir} holds another run: {'; '.join(changed)}{hint}. "
            "Use a new --out, or the run's own options and benchmarks file to resume it."
        )

    def save(self, out_dir: Path) -> None:
        tmp = out_dir / (MANIFEST_FILE + ".tmp")
        tmp.write_text(json.dumps(asdict(self), indent=2, sort_keys=True))
        tmp.replace(out_dir / MANIFEST_FILE)

    @classmethod
    def load(cls, out_dir: Path) -> RunManifest:
        path = out_dir / MANIFEST_FILE
        try:
            return cls(**json.loads(path.read_text()))
        except FileNotFoundError as err:
            raise ResultsFileError(f"{out_dir} is not a leaderboard run: no {MANIFEST_FILE}") from err
        except (json.JSONDecodeError, TypeError) as err:
            raise ResultsFileError(f"{path}: malformed manifest ({err})") from err


def prepare_out_dir(out_dir: Path) -> None:
    """Create ``out_dir`` or fail clearly when it cannot be written."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ResultsFileError(f"output path {out_dir} exists and is not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        raise ResultsFileError(f"cannot write to output directory {out_dir}: {err.strerror or err}") from err
