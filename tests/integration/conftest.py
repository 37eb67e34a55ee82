"""The running vehicle host fixture for protocol tests: real UDP on loopback, real MAVLink 2."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.fixtures import RunningHost, start_host, stop_host


@pytest.fixture
def vehicles() -> Iterator[RunningHost]:
    rh = start_host()
    yield rh
    stop_host(rh)
