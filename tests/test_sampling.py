"""The one linear interpolation (systems/sampling.py) against values known by construction."""

import numpy as np

from systems.sampling import interp_columns


def test_interpolates_each_column_linearly_and_holds_the_ends():
    t = np.array([0.0, 1.0, 3.0])
    values = np.column_stack([[0.0, 2.0, 6.0], [1.0, 1.0, -1.0]])
    out = interp_columns([-1.0, 0.5, 2.0, 5.0], t, values)
    assert np.allclose(out, [[0.0, 1.0], [1.0, 1.0], [4.0, 0.0], [6.0, -1.0]])
    assert np.allclose(interp_columns([0.5], t, values[:, 0]), [1.0])
