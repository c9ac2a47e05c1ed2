"""Forms of training data a user may hand over: a 1-D array (one demonstration of one
coordinate), an object array of ragged demonstrations, and complex arrays (refused: converting
them to float would drop the imaginary part with only a NumPy warning)."""

from __future__ import annotations

import numpy as np
import pytest

from dsmotion.data import Demonstrations, Trajectory
from dsmotion.errors import DemonstrationError
from dsmotion.learners._base import to_demonstrations


def _reach(n: int = 200) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return 0.3 * (1 - (10 * s**3 - 15 * s**4 + 6 * s**5))


def test_a_1d_array_is_one_demonstration_of_one_coordinate() -> None:
    x = _reach()
    d = to_demonstrations(x, dt=0.01)
    assert d.n_demos == 1 and d.dim == 1
    np.testing.assert_array_equal(d[0].positions[:, 0], x)
    # the same as the list form from_arrays already read as (T, 1)
    np.testing.assert_array_equal(to_demonstrations([x], dt=0.01)[0].positions, d[0].positions)


def test_an_object_array_of_ragged_demonstrations_is_a_list() -> None:
    a, b = np.c_[_reach(150), _reach(150)], np.c_[_reach(220), -_reach(220)]
    ragged = np.empty(2, dtype=object)
    ragged[0], ragged[1] = a, b
    d = to_demonstrations(ragged, dt=0.01)
    assert d.n_demos == 2 and [tr.n_points for tr in d] == [150, 220]


@pytest.mark.parametrize("form", ["list", "single", "times", "trajectory"])
def test_complex_arrays_are_refused(form: str) -> None:
    x = np.c_[_reach(), _reach()]
    t = 0.01 * np.arange(x.shape[0])
    with pytest.raises(DemonstrationError, match="must be real numbers"):
        if form == "list":
            to_demonstrations([x.astype(complex)], dt=0.01)
        elif form == "single":
            to_demonstrations(x + 0j, dt=0.01)
        elif form == "times":
            to_demonstrations([x], t=[t + 0j])
        else:
            Trajectory(t, x + 1j, np.zeros_like(x))
    assert isinstance(Demonstrations.from_arrays([x], dt=0.01), Demonstrations)
