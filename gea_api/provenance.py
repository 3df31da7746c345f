"""What a resumable output directory records about how it was made, and how a rerun checks it is the same.

``gea-leaderboard run`` (``manifest.json`` of a run) and ``gea-collect`` (``manifest.json`` of a
dataset) both record :func:`provenance` and a resume *identity*: the values that decide which
episodes run and what they record. A rerun into the same directory computes its own identity and
continues only if :func:`identity_changes` finds none; each tool words the refusal for its users.
"""

from __future__ import annotations

import platform
import subprocess
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

# The packages whose versions can change an episode or a score (simulators, agents, readers).
TRACKED_PACKAGES = (
    "gea-suite", "gymnasium", "numpy", "minigrid", "metaworld", "mujoco", "torch",
    "stable-baselines3", "transformers", "rliable", "ray", "pyarrow", "pillow",
)


def git_commit(repo: Path | None = None) -> str | None:
    """The checkout's commit (None outside a git checkout, e.g. an installed wheel)."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=repo or Path(__file__).parent, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None


def package_versions(names: Iterable[str] = TRACKED_PACKAGES) -> dict[str, str]:
    """Installed versions of ``names``; a package that is not installed is left out."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def provenance() -> dict[str, Any]:
    """Commit, package versions and Python version, as both manifests record them."""
    return {"git_commit": git_commit(), "packages": package_versions(), "python": platform.python_version()}


@dataclass(frozen=True)
class IdentityChange:
    key: str
    recorded: Any  # in the directory's manifest
    asked: Any  # by this command


def identity_changes(recorded: Mapping[str, Any], asked: Mapping[str, Any]) -> list[IdentityChange]:
    """The identity values of ``asked`` that differ from ``recorded``, in ``asked``'s order.

    A key that ``recorded`` lacks was written before that value was recorded: it is not compared
    (a tool whose older manifests imply a value fills it in before comparing, as the leaderboard's
    ``invalid_action: "raise"``), so directories made by an older version still resume.
    """
    return [IdentityChange(key, recorded[key], value) for key, value in asked.items()
            if key in recorded and recorded[key] != value]
