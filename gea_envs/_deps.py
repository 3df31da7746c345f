"""Optional simulator dependencies: a missing one is an error that names the pip extra."""

from __future__ import annotations

import importlib
from types import ModuleType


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
