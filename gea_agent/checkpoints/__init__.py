"""Checkpoints that ship inside the package, resolved by name (``--agent gea:tiny``).

Every directory here is one shipped checkpoint, named ``<scheme>-<name>``: ``gea-tiny`` is
``gea:tiny``, ``sb3-babyai-GoToRedBallNoDists-ppo`` is ``sb3:babyai-GoToRedBallNoDists-ppo``.
Nothing lists the files inside a checkpoint, so retraining one only replaces its directory, and
adding one only adds a directory (package data in pyproject takes every file below).
"""

from __future__ import annotations

from pathlib import Path

SHIPPED_DIR = Path(__file__).resolve().parent


class UnknownCheckpointError(ValueError):
    """A checkpoint argument is neither an existing directory nor a shipped checkpoint's name."""


def shipped_checkpoints(scheme: str | None = None) -> dict[str, Path]:
    """``"<scheme>:<name>" -> directory`` of every shipped checkpoint (of ``scheme`` only, if given)."""
    found = {}
    for path in sorted(SHIPPED_DIR.iterdir()):
        head, sep, name = path.name.partition("-")
        if not path.is_dir() or not sep or path.name.startswith(("_", ".")):
            continue  # __pycache__ and the like are not checkpoints
        if scheme is None or head == scheme:
            found[f"{head}:{name}"] = path
    return found


def resolve_checkpoint(scheme: str, arg: str) -> Path:
    """The directory ``arg`` names: an existing path, else the shipped checkpoint of that name.

    Accepted names for ``gea-tiny``: ``tiny``, ``gea-tiny`` and the path it had before it became
    package data, ``checkpoints/gea-tiny`` (so the commands of earlier runs keep working).
    """
    path = Path(arg).expanduser()
    if path.exists():
        return path
    shipped = shipped_checkpoints(scheme)
    for candidate in _names(scheme, arg):
        if f"{scheme}:{candidate}" in shipped:
            return shipped[f"{scheme}:{candidate}"]
    listing = ", ".join(shipped) or "none"
    raise UnknownCheckpointError(
        f"{arg!r} is no directory and no shipped {scheme} checkpoint; shipped {scheme} checkpoints: {listing} "
        f"(--agent {scheme}:NAME), or give the path of a training directory"
    )


def init_provenance(arg: str) -> dict[str, str | None]:
    """Where a fine-tune (gea-rl, gea-iql, gea-sft --init) started and its training budget in words, read now.

    A shipped checkpoint is recorded by its agent name (``gea:generalist``), which resolves on any
    install, not by this machine's path to the package; any other checkpoint by its path.
    """
    from gea_api.agents import describe_agent

    budget = describe_agent(f"gea:{arg}")
    path = resolve_checkpoint("gea", arg)
    shipped = {directory.resolve(): name for name, directory in shipped_checkpoints("gea").items()}
    return {"init": shipped.get(path.resolve(), str(path)),
            "init_training": None if budget.startswith("not stated") else budget}


def _names(scheme: str, arg: str) -> list[str]:
    """The shipped names ``arg`` may mean: ``NAME``, ``<scheme>-NAME``, ``checkpoints/<scheme>-NAME``."""
    parts = Path(arg).parts
    if len(parts) == 2 and parts[0] == "checkpoints":
        arg = parts[1]
    prefix = f"{scheme}-"
    return [arg, arg[len(prefix):]] if arg.startswith(prefix) else [arg]
