"""Signals sampled at other times: the one linear interpolation of the project's arrays."""

import numpy as np


def interp_columns(t_new, t, values) -> np.ndarray:
    """Each column of `values` (K, n) or (K,), sampled at times `t` (K,, increasing), linearly
    interpolated at `t_new` (M,) and held at the ends; returns (M, n) (or (M,) for 1-D)."""
    values = np.asarray(values, dtype=float)
    t_new = np.asarray(t_new, dtype=float)
    t = np.asarray(t, dtype=float)
    if values.ndim == 1:
        return np.interp(t_new, t, values)
    out = np.empty((t_new.shape[0], values.shape[1]))
    for j in range(values.shape[1]):
        out[:, j] = np.interp(t_new, t, values[:, j])
    return out
