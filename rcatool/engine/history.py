"""The rows an engine keeps: the last stretch of every per-sample array, plus the current block.

The fits around an alarm, the move test and the re-scan after a dismissed
alarm read back at most ``HISTORY_S`` of rows; the kernels write the current
block in place. Only the kept rows are ever copied.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Joined", "History"]


class Joined:
    """Read access to ``tail`` followed by ``block`` as one array (no copy of the block).

    A slice inside the block is a (writable) view of it; a slice across both is
    a new array; integer and (row, column) indexing work as on an ndarray.
    """

    __slots__ = ("tail", "block", "nt")

    def __init__(self, tail: np.ndarray, block: np.ndarray):
        self.tail, self.block, self.nt = tail, block, len(tail)

    def __len__(self) -> int:
        return self.nt + len(self.block)

    def __getitem__(self, key):
        row, rest = (key[0], key[1:]) if isinstance(key, tuple) else (key, ())
        nt = self.nt
        if isinstance(row, slice):
            a, b, _ = row.indices(len(self))
            if a >= nt:
                return self.block[(slice(a - nt, max(a, b) - nt),) + rest]
            if b <= nt:
                return self.tail[(slice(a, b),) + rest]
            return np.concatenate([self.tail[(slice(a, nt),) + rest],
                                   self.block[(slice(0, b - nt),) + rest]])
        i = int(row)
        if i < 0:
            i += len(self)
        return self.block[(i - nt,) + rest] if i >= nt else self.tail[(i,) + rest]


class History:
    """The last rows of every per-sample array (at least ``keep``), plus the current block.

    ``a[key]`` reads as one array over [0, n): the rows kept from earlier blocks
    followed by the current block, which the kernels write in place. Only the
    kept rows are ever copied (when blocks are shorter than ``keep``).
    """

    def __init__(self):
        self.a: dict[str, Joined] = {}
        self.g0 = 0          # global index of row 0
        self.n = 0
        self._tail: dict | None = None
        self._block: dict | None = None

    def append(self, new: dict[str, np.ndarray], keep: int):
        if self._block is None:
            tail = {k: v[:0] for k, v in new.items()}
        else:
            drop = max(0, self.n - keep)
            tail = {}
            for k in new:
                t, b = self._tail[k], self._block[k]
                tail[k] = b[drop - len(t):] if drop >= len(t) else np.concatenate([t[drop:], b])
            self.g0 += drop
        self._tail, self._block = tail, new
        self.a = {k: Joined(tail[k], new[k]) for k in new}
        self.n = len(tail["t"]) + len(new["t"])
