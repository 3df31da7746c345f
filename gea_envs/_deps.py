"""Optional simulator dependencies: a missing one is an error that names the pip extra."""

from __future__ import annotations

import contextlib
import importlib
import re
from collections.abc import Iterator
from importlib import metadata
from types import ModuleType

DISTRIBUTION = "gea-suite"


class MissingDependencyError(ImportError):
    """An optional dependency is not installed; the message gives the pip command."""


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` or fail with ``pip install 'gea-suite[extra]'`` in the message."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingDependencyError(
            f"{purpose} needs the Python package {module!r}, which is not installed: "
            f"pip install -e '.[{extra}]' (or pip install 'gea-suite[{extra}]')"
        ) from err


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def extras_providing(module: str) -> list[str]:
    """The pip extras of gea-suite that install ``module`` (read from the installed metadata, so
    pyproject stays the one list); ``[]`` when none does or the metadata is missing."""
    wanted = _normalise(module.split(".")[0])
    try:
        requires = metadata.requires(DISTRIBUTION) or []
    except metadata.PackageNotFoundError:
        return []
    extras = set()
    for requirement in requires:
        name = re.match(r"[A-Za-z0-9._-]+", requirement)
        extra = re.search(r"extra\s*==\s*[\"']([^\"']+)[\"']", requirement)
        if name and extra and _normalise(name.group(0)) == wanted and extra.group(1) != "all":
            extras.add(extra.group(1))
    return sorted(extras)


def missing_extra(err: ModuleNotFoundError, purpose: str) -> MissingDependencyError | None:
    """``err`` as an error naming the pip extra that installs the missing module (``None`` if no
    extra does: then it is a bug, not a missing install, and should surface as it is)."""
    module = (err.name or "").split(".")[0]
    extras = extras_providing(module)
    if not extras:
        return None
    others = f" (also in: {', '.join(extras[1:])})" if len(extras) > 1 else ""
    return MissingDependencyError(
        f"{purpose} needs the Python package {module!r}, which is not installed: "
        f"pip install 'gea-suite[{extras[0]}]'{others}, or pip install -e '.[{extras[0]}]' in a checkout"
    )


@contextlib.contextmanager
def extra_imports(purpose: str) -> Iterator[None]:
    """Imports of packages that come with an extra: a missing one raises :class:`MissingDependencyError`
    naming the extra, instead of a bare ``ModuleNotFoundError`` (a module no extra provides still raises
    as it is). For a console script's module-level imports, which run before its ``main``::

        with extra_imports("gea-bc"):
            import torch
    """
    try:
        yield
    except ModuleNotFoundError as err:
        missing = missing_extra(err, purpose)
        if missing is None:
            raise
        raise missing from err
