"""Flat float state vectors of the estimation blocks: named layouts and fast writes.

The Drake blocks keep their state as discrete-state vectors (copies of a vector, no Python
objects in the context). `VectorLayout` names the groups of such a vector once (a Drake
`namedview` whose fields are the groups' elements, `group_0, group_1, ...` for a group of
several) and gives each group's slice; `FloatWriter` writes Python floats into a slice fast.
"""

from __future__ import annotations

import functools
import struct

import numpy as np
from pydrake.common.containers import namedview


class VectorLayout:
    """Named groups of one flat vector, in order.

    Args:
        name: the namedview's class name.
        groups: (name, size) pairs; a group of size 1 is one field `name`, a larger one the
            fields `name_0` ... `name_{size-1}`.

    Attributes:
        view: the namedview class over the whole vector (`layout.view(vector).P_0`).
        slices: group name -> slice of the vector.
        size: the vector's length.
    """

    def __init__(self, name: str, groups):
        self.slices = {}
        fields = []
        for group, size in groups:
            start = len(fields)
            fields += [group] if size == 1 else [f"{group}_{i}" for i in range(size)]
            self.slices[group] = slice(start, len(fields))
        self.size = len(fields)
        self.view = namedview(name, fields, sanitize_field_names=False)

    @property
    def groups(self) -> tuple:
        return tuple(self.slices)

    def span(self, first: str, last: str) -> slice:
        """The slice from group `first` to group `last` (both included; contiguous)."""
        return slice(self.slices[first].start, self.slices[last].stop)

    def zeros(self) -> np.ndarray:
        return np.zeros(self.size)


class FloatWriter:
    """`write(*values)` writes floats into a slice of a C-contiguous float64 array with
    struct.pack_into on the array's buffer: a few times faster than numpy's conversion of a
    Python list (`array[slice] = values`), with the same result. The count must match."""

    def __init__(self, array: np.ndarray, sl: slice):
        if not (array.dtype == np.float64 and array.flags.c_contiguous):
            raise ValueError("need a C-contiguous float64 array")
        self._array, self._start, self._count = array, sl.start, sl.stop - sl.start
        self._bind()

    def _bind(self) -> None:
        self.write = functools.partial(struct.Struct(f"{self._count}d").pack_into,
                                       memoryview(self._array).cast("B"), 8 * self._start)

    def __getstate__(self):  # a memoryview cannot be pickled: bound again on loading
        return {k: v for k, v in self.__dict__.items() if k != "write"}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind()


def contiguous(P: np.ndarray) -> np.ndarray:
    """P itself if it is a C-contiguous float64 array (what ndarray.dot(out=) needs), else a copy."""
    return P if P.dtype == np.float64 and P.flags.c_contiguous else np.ascontiguousarray(P, dtype=float)
