"""IndexedMessages' row check: the compiled kernels index the message table through it unchecked, so
an index outside the table must be refused when the view is built, whether the index's span is
measured there or handed over by the batch engine (which measures it once per batch shape)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from simulated_vehicles.batch.engine import _slots
from swarmctl.core.state import IndexedMessages


def _table(rows: int) -> SimpleNamespace:
    return SimpleNamespace(robot_id=np.arange(rows), pos_m=np.zeros((rows, 2)))


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, np.int64)
    a.flags.writeable = False
    return a


def test_an_index_outside_the_table_is_refused() -> None:
    for bad in ([[0, 6]], [[-1, 0]]):
        with pytest.raises(ValueError, match="outside a table of 6 rows"):
            IndexedMessages(_table(6), np.array(bad))
        with pytest.raises(ValueError, match="outside a table of 6 rows"):
            IndexedMessages(_table(6), _read_only(np.array(bad)))


def test_a_span_handed_over_is_checked_against_the_table() -> None:
    idx = _read_only(np.array([[0, 1], [2, 3]]))
    IndexedMessages(_table(4), idx, span=(0, 3))
    with pytest.raises(ValueError, match="outside a table of 3 rows"):
        IndexedMessages(_table(3), idx, span=(0, 3))


def test_a_span_for_an_index_the_caller_can_still_change_is_measured_instead() -> None:
    """A writeable index is copied and its span measured on the copy: a wrong span changes nothing."""
    idx = np.array([[0, 9]])
    with pytest.raises(ValueError, match="outside a table of 4 rows"):
        IndexedMessages(_table(4), idx, span=(0, 1))


def test_the_engines_slot_span_is_its_index_span() -> None:
    for e, n in ((1, 1), (3, 5), (40, 18)):
        index, valid, span = _slots(e, n)
        assert not index.flags.writeable and not valid.flags.writeable
        assert span == (int(index.min()), int(index.max())) == (0, e * n - 1)
        IndexedMessages(_table(e * n), index, span=span)  # accepted as it is
