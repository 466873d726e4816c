"""pytest plugin installed with egoframe (entry point ``pytest11``): fixtures for contract tests."""

from __future__ import annotations

import pytest


@pytest.fixture
def egoframe_registry():
    """A registry freshly loaded from the installed entry points."""
    from egoframe.registry import Registry

    return Registry.from_entry_points()
