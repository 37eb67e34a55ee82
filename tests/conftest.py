"""Every test belongs to one tier, by its folder: `pytest -m unit` runs in seconds."""

from __future__ import annotations

from pathlib import Path

import pytest

TIERS = ("unit", "scenario", "integration", "faults")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier not in TIERS:
            raise pytest.UsageError(f"{item.nodeid}: tests live in one of tests/{{{','.join(TIERS)}}}/")
        item.add_marker(getattr(pytest.mark, tier))
