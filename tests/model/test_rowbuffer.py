from __future__ import annotations

import weakref

import numpy as np
import pytest

from jerboa_lab.model.rowbuffer import RowBuffer


def _rows(a: int, b: int) -> dict[str, np.ndarray]:
    return {"t": np.arange(a, b, dtype=np.float64), "k": np.arange(a, b, dtype=np.int32)}


def test_keeps_the_newest_rows_in_order_across_moves():
    buf = RowBuffer(100, spare_rows=30)
    held = []
    for a in range(0, 1000, 7):
        buf.append(_rows(a, a + 7))
        held.append((a, buf.newest(50)))
        got = buf.newest()
        hi = a + 7
        assert len(buf) == min(hi, 100)
        assert np.array_equal(got["t"], np.arange(max(0, hi - 100), hi))
        assert np.array_equal(got["k"], got["t"].astype(np.int32))
    # views taken earlier still hold what they held (moves copy, they never rewrite)
    for a, view in held:
        hi = a + 7
        assert np.array_equal(view["t"], np.arange(max(0, hi - 50), hi))


def test_append_larger_than_keep_and_other_columns_refused():
    buf = RowBuffer(10)
    buf.append(_rows(0, 25))
    assert np.array_equal(buf.newest()["t"], np.arange(15, 25))
    assert buf.newest(3)["t"].tolist() == [22.0, 23.0, 24.0]
    assert buf.newest(0)["t"].size == 0
    with pytest.raises(ValueError, match="differ"):
        buf.append({**_rows(25, 27), "x": np.array([1.5, 2.5])})
    with pytest.raises(ValueError, match="differ"):
        buf.newest(3, then={"t": np.array([25.0])})
    assert np.array_equal(buf.newest()["t"], np.arange(15, 25))  # nothing half-written


def test_rows_after_the_kept_ones_are_read_but_not_kept():
    buf = RowBuffer(10, spare_rows=5)
    buf.append(_rows(0, 8))
    view = buf.newest(3, then=_rows(8, 10))
    assert view["t"].tolist() == [5.0, 6.0, 7.0, 8.0, 9.0]
    assert len(buf) == 8
    buf.append(_rows(8, 9))  # the next append writes where the provisional rows were
    assert buf.newest()["t"].tolist() == list(map(float, range(9)))
    assert buf.newest(2, then=_rows(9, 17))["t"].tolist() == list(map(float, range(7, 17)))


def test_moves_reuse_arrays_that_no_view_holds_and_never_those_a_view_holds():
    # weak references: the test must not hold the arrays itself
    buf = RowBuffer(10, spare_rows=5)
    buf.append(_rows(0, 10))
    first = weakref.ref(buf._cols["t"])
    buf.append(_rows(10, 16))  # full (10 + 6 > 15): moves to new arrays
    second = weakref.ref(buf._cols["t"])
    assert buf._cols["t"] is not first()
    buf.append(_rows(16, 22))  # full again: nothing holds the first arrays, so they come back
    assert buf._cols["t"] is first()
    held = buf.newest(4)  # a reader's view of the current (first) arrays
    before = held["t"].copy()
    buf.append(_rows(22, 28))  # moves to the second arrays
    assert buf._cols["t"] is second()
    buf.append(_rows(28, 34))  # the first arrays are held by the view: fresh ones
    assert buf._cols["t"] is not first() and buf._cols["t"] is not second()
    assert np.array_equal(held["t"], before)  # the reader's rows never changed
    assert np.array_equal(buf.newest()["t"], np.arange(24, 34))
