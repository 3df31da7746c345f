"""Shared test helper: ManiSkill (SAPIEN) needs a Vulkan device; without one, skip naming the set-up."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import pytest

NO_VULKAN = "found no usable Vulkan device"  # the RuntimeError gea_envs.domains.maniskill raises


@contextmanager
def skip_without_vulkan() -> Iterator[None]:
    """Run the block; if it fails for want of Vulkan, skip with a reason naming the extra (so the
    conftest's CI=true guard turns the skip into a failure)."""
    try:
        yield
    except RuntimeError as err:
        if NO_VULKAN in str(err):
            pytest.skip(f"the maniskill extra needs Vulkan (run scripts/install-system-deps.sh): {err}")
        raise
