"""The people tracker's tables: its legs and people as rows of named columns, and two small
exact helpers its per-scan step uses (vector lengths, a numpy-identical percentile).

A table keeps its rows in the order of their increasing ids, so a row is found from its id by
bisection and every step of the tracker is a few numpy operations over all rows (a moving
robot in a room tracks 40-80 legs), not a Python loop over track objects.
"""

from __future__ import annotations

import math
from typing import List, Tuple

import numpy as np


class Rows:
    """Rows of named columns (numpy arrays along their first axis), kept in the order of their
    increasing `id`: the tracker's legs or people, one row each. A row is found from its id
    by bisection; rows are added at the end and dropped by a mask, the order kept."""

    COLUMNS: Tuple[Tuple[str, tuple, type], ...] = ()

    def __init__(self):
        for name, shape, dtype in self.COLUMNS:
            setattr(self, name, np.zeros((0,) + shape, dtype))

    def __len__(self) -> int:
        return int(self.id.size)

    def rows(self, ids) -> np.ndarray:
        """The rows of `ids` (-1 for an id that is no row, and for -1: ids are never negative)."""
        ids = np.asarray(ids, dtype=np.int64)
        if not len(self):
            return np.full(ids.shape, -1)
        r = np.minimum(np.searchsorted(self.id, ids), len(self) - 1)
        return np.where(self.id[r] == ids, r, -1)

    def append(self, **values) -> None:
        d = self.__dict__
        for name, shape, dtype in self.COLUMNS:
            d[name] = np.concatenate([d[name], np.asarray(values[name], dtype).reshape((-1,) + shape)])

    def keep(self, mask: np.ndarray) -> None:
        d = self.__dict__
        for name, _, _ in self.COLUMNS:
            d[name] = d[name][mask]


class LegRows(Rows):
    """The leg tracks: an alpha-beta filter each on the leg's centre (W).

    id; xy, v (L, 2) position [m] and velocity [m/s]; t_seen, t_start [s]; centroid (L, 2) of
    its last candidate's returns; person the person it belongs to (-1: nobody); width_m of
    its last candidate; foreground: running share of its recent scans off the scenery;
    t_on_scenery: since when it has been on the scenery (inf: it is not)."""

    COLUMNS = (("id", (), np.int64), ("xy", (2,), float), ("v", (2,), float), ("t_seen", (), float),
               ("t_start", (), float), ("centroid", (2,), float), ("person", (), np.int64),
               ("width_m", (), float), ("foreground", (), float), ("t_on_scenery", (), float))


class PersonRows(Rows):
    """The people: pairs (or one, while the other is hidden) of leg tracks.

    id; legs (P, 2) his leg track ids in the order he took them (-1: none; the first is
    always set); t_start, t_update [s]; xy, v (P, 2) the legs' midpoint [m] and its smoothed
    velocity [m/s]; pred (P, 2) where he is predicted on this scan; heading [rad]; confirmed;
    start_xy, travel_set, travel_m: where he was first placed and the farthest his midpoint
    has been from there; lost_leg_xy (NaN: none), lost_leg_t (-inf: never): where and when his
    other leg was last seen; start_legs (P, 2, 2) where his legs were when he was made (NaN:
    none). `gaps` (a list per row, beside the columns): (t, inter-leg distance) of his recent
    scans with both legs seen."""

    COLUMNS = (("id", (), np.int64), ("legs", (2,), np.int64), ("t_start", (), float),
               ("xy", (2,), float), ("v", (2,), float), ("pred", (2,), float), ("heading", (), float),
               ("t_update", (), float), ("confirmed", (), bool), ("start_xy", (2,), float),
               ("travel_set", (), bool), ("travel_m", (), float), ("lost_leg_xy", (2,), float),
               ("lost_leg_t", (), float), ("start_legs", (2, 2), float))

    def __init__(self):
        super().__init__()
        self.gaps: List[List[Tuple[float, float]]] = []

    def append(self, **values) -> None:
        n = np.asarray(values["id"]).size
        super().append(**values)
        self.gaps.extend([] for _ in range(n))

    def keep(self, mask: np.ndarray) -> None:
        super().keep(mask)
        self.gaps = [g for g, k in zip(self.gaps, mask) if k]

    def remove_leg(self, row: int, leg_id: int) -> None:
        """Take the leg out of his list (the other, if any, moves first)."""
        a, b = self.legs[row]
        self.legs[row] = (b, -1) if a == leg_id else ((a, -1) if b == leg_id else (a, b))


def percentile_linear(sorted_values: List[float], q: float) -> float:
    """The q-th percentile of sorted floats by linear interpolation between the closest ranks:
    numpy's `np.percentile` (its default method) in Python floats, the same arithmetic (for
    the few values of a gait window a numpy call costs more than the arithmetic)."""
    n = len(sorted_values)
    v = (n - 1) * (q / 100.0)
    if v >= n - 1:
        return sorted_values[-1]
    i = math.floor(v)
    g = v - i
    a, b = sorted_values[i], sorted_values[i + 1]
    d = b - a
    return b - d * (1.0 - g) if g >= 0.5 else a + d * g


def hypot_rows(d: np.ndarray) -> np.ndarray:
    """Lengths of the vectors along the last axis (..., 2)."""
    return np.hypot(d[..., 0], d[..., 1])
