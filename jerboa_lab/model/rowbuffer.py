"""An append-only column store for live telemetry: appends copy rows in, reads are views.

The live converter appends a few dozen rows per update and the dashboard reads the newest
seconds 32 times a second. Concatenating parts on every read cost a copy of everything read;
here a read is one slice per column. Space a reader may hold is never written again: when the
arrays are full, the newest ``keep_rows`` move to other arrays, and views taken before stay
valid. The arrays moved from are reused at the next move when no view of them is left (a
reference count), so a long session allocates nothing after its first moves.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping

import numpy as np


def _unreferenced(cols: Mapping[str, np.ndarray]) -> bool:
    """True if nothing but ``cols`` holds these arrays (no reader's view is left)."""
    # the references counted for each: the mapping's, the generator's variable, the argument
    return all(sys.getrefcount(a) <= 3 for a in cols.values())


class RowBuffer:
    """The newest ``keep_rows`` rows of equal-length named columns."""

    def __init__(self, keep_rows: int, spare_rows: int | None = None):
        if keep_rows < 1:
            raise ValueError("keep_rows must be >= 1")
        self.keep_rows = int(keep_rows)
        # rows appended between two moves. A move copies keep_rows (4 per appended row with
        # the default); memory stays within 1.25 x keep_rows, and resident memory saw-tooths
        # by a quarter of it instead of doubling before each move.
        self.spare_rows = max(1, int(spare_rows if spare_rows is not None else keep_rows // 4))
        self._cols: dict[str, np.ndarray] = {}
        self._spare: dict[str, np.ndarray] = {}  # the arrays of before the last move
        self._start = 0  # first kept row in the arrays
        self._end = 0  # one past the last row

    def __len__(self) -> int:
        return self._end - self._start

    def append(self, columns: Mapping[str, np.ndarray]) -> None:
        """Copy rows in (every column the same length); drop rows beyond ``keep_rows``.

        The first append fixes the columns; later ones must bring the same (the live converter
        always produces the whole telemetry schema).
        """
        m = len(next(iter(columns.values()))) if columns else 0
        if m == 0:
            return
        if not self._cols:
            cap = self.keep_rows + self.spare_rows
            self._cols = {k: np.empty(cap, np.asarray(v).dtype) for k, v in columns.items()}
        self._check(columns)
        cap = len(next(iter(self._cols.values())))
        if self._end + m > cap:
            self._move(m)
        e = self._end
        for k, v in columns.items():
            self._cols[k][e : e + m] = v
        self._end = e + m
        self._start = max(self._start, self._end - self.keep_rows)

    def newest(
        self, n: int | None = None, then: Mapping[str, np.ndarray] | None = None
    ) -> dict[str, np.ndarray]:
        """Views of the newest ``n`` rows (all kept rows if None), followed by ``then``'s rows.

        ``then`` (same columns) is written after the kept rows without being kept: the next
        :meth:`append` writes over it, so those rows of a view are only meant to be read
        before then (provisional rows, replaced by their final values of the same times).
        """
        m = 0
        if then is not None and self._cols:
            self._check(then)
            m = len(next(iter(then.values())))
            if self._end + m > len(next(iter(self._cols.values()))):
                self._move(m)
            e = self._end
            for k, v in then.items():
                self._cols[k][e : e + m] = v
        s = self._start if n is None else max(self._start, self._end - max(0, int(n)))
        return {k: v[s : self._end + m] for k, v in self._cols.items()}

    def _move(self, m: int) -> None:
        """New arrays holding the newest rows that stay, with room for ``m`` more and spare."""
        s = min(self._end, max(self._start, self._end + m - self.keep_rows))
        kept = self._end - s
        cap = max(self.keep_rows, m) + self.spare_rows
        reuse = self._spare if _unreferenced(self._spare) else {}
        new = {}
        for k, v in self._cols.items():
            a = reuse.get(k)
            if a is None or len(a) < cap or a.dtype != v.dtype:
                a = np.empty(cap, v.dtype)
            a[:kept] = v[s : self._end]
            new[k] = a
        self._spare = self._cols
        self._cols, self._start, self._end = new, 0, kept

    def _check(self, columns: Mapping[str, np.ndarray]) -> None:
        if columns.keys() != self._cols.keys():
            raise ValueError(
                f"columns {sorted(columns)} differ from the buffer's {sorted(self._cols)}"
            )
