from __future__ import annotations

import weakref

import numpy as np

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


def test_append_larger_than_keep_and_column_changes():
    buf = RowBuffer(10)
    buf.append(_rows(0, 25))
    assert np.array_equal(buf.newest()["t"], np.arange(15, 25))
    assert buf.newest(3)["t"].tolist() == [22.0, 23.0, 24.0]
    buf.append({**_rows(25, 27), "x": np.array([1.5, 2.5]), "b": np.array([True, True])})
    new = buf.newest()
    assert np.isnan(new["x"][:8]).all() and new["x"][8:].tolist() == [1.5, 2.5]
    assert not new["b"][:8].any() and new["b"][8:].all()
    assert np.array_equal(new["t"], np.arange(17, 27))
    assert buf.newest(0)["t"].size == 0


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
