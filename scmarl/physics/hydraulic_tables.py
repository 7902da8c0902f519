"""Cached per-soil tables of Se(x), K(x) for the compiled integrator (``hydraulics="tabulated"``).

HYDRUS evaluates the hydraulic functions from tables instead of their closed forms; this module
keeps the tables of the compiled CPU integrator (:mod:`scmarl.physics.column_integrator`, whose
:func:`~scmarl.physics.column_integrator.build_table` builds one, and whose node evaluation reads
them). A table depends on (α, n, Ks, l) only, so one is built per distinct soil and reused by
every later step on it; a batch of columns gets the tables of its distinct soils stacked and the
index of each column's. docs/physics.md, "Tabulated hydraulic functions", gives the grid and the
measured error bound.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from scmarl.physics.hydraulics import K_SATURATION_BAND
from scmarl.physics.kernels import HEAD_ITERATE_BOUNDS

#: Distinct soils whose tables are kept (least recently used ones are dropped beyond it). One
#: table holds 8 kB per octave of α|h| it spans (x_b = 1e-3 to α·10⁴ m): about 0.2 MB.
TABLE_CACHE_SOILS = 256

# Columns of the integrator's soil rows [θr, θs, α, n, Ks, l, Ss] that the tables depend on.
_KEY_COLUMNS = slice(2, 6)


class HydraulicTables:
    """A least-recently-used cache of the compiled integrator's hydraulic tables.

    Args:
        max_soils: distinct soils kept (:data:`TABLE_CACHE_SOILS`).

    Examples:
        >>> import numpy as np
        >>> soil = np.array([[0.078, 0.43, 3.6, 1.56, 0.2496, 0.5, 1e-5]] * 3)
        >>> tables, info, table_of = HydraulicTables().for_columns(soil)
        >>> tables.shape[0], table_of.tolist()
        (1, [0, 0, 0])
    """

    def __init__(self, max_soils: int = TABLE_CACHE_SOILS) -> None:
        if max_soils < 1:
            raise ValueError(f"max_soils must be >= 1, got {max_soils}")
        self.max_soils = max_soils
        self._tables: OrderedDict[bytes, tuple[np.ndarray, int]] = OrderedDict()
        self._last: tuple[bytes, np.ndarray, np.ndarray] | None = None
        self._lock = threading.Lock()

    def table(self, alpha: float, n: float, ks: float, l: float) -> tuple[np.ndarray, int]:
        """The table of one soil and its base index (built on first use)."""
        key = np.array([alpha, n, ks, l], dtype=np.float64).tobytes()
        with self._lock:
            hit = self._tables.get(key)
            if hit is not None:
                self._tables.move_to_end(key)
                return hit
        from scmarl.physics.column_integrator import build_table

        x_hi = alpha * abs(HEAD_ITERATE_BOUNDS[0])
        tab, base = build_table(alpha, n, ks, l, K_SATURATION_BAND, x_hi)
        entry = (tab, int(base))
        with self._lock:
            self._tables[key] = entry
            while len(self._tables) > self.max_soils:
                self._tables.popitem(last=False)
        return entry

    def for_columns(self, soil: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The integrator's ``tables`` [T, I, 8], ``table_info`` [T, 2] and ``table_of`` [C]
        for columns with the soil rows ``soil`` [C, 7] (θr, θs, α, n, Ks, l, Ss)."""
        keys = np.ascontiguousarray(soil[:, _KEY_COLUMNS], dtype=np.float64)
        if keys.shape[0] and (keys == keys[0]).all():  # one soil: skip the sort
            uniq, table_of = keys[:1], np.zeros(keys.shape[0], dtype=np.int64)
        else:
            uniq, table_of = np.unique(keys, axis=0, return_inverse=True)
            table_of = table_of.reshape(-1).astype(np.int64)
        ukey = uniq.tobytes()
        last = self._last
        if last is not None and last[0] == ukey:
            return last[1], last[2], table_of
        entries = [self.table(*(float(v) for v in row)) for row in uniq]
        rows = max(e[0].shape[0] for e in entries)
        tables = np.zeros((len(entries), rows, entries[0][0].shape[1]))
        info = np.zeros((len(entries), 2), dtype=np.int64)
        for i, (tab, base) in enumerate(entries):
            tables[i, : tab.shape[0]] = tab
            info[i] = (base, tab.shape[0])
        self._last = (ukey, tables, info)
        return tables, info, table_of


#: The process's cache, shared by every solver.
SHARED_TABLES = HydraulicTables()


def no_tables(n_columns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The integrator's table arguments for columns that all use the closed forms."""
    return (
        np.zeros((1, 1, 8)),
        np.zeros((1, 2), dtype=np.int64),
        np.full(n_columns, -1, dtype=np.int64),
    )
