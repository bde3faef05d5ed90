"""The impulse filter's realization against scipy.signal.tf2ss, its oracle.

The simulator writes the controllable canonical form out itself so that it does
not import scipy.signal (seconds of start-up); it must be the very realization
tf2ss gives (the direct term aside), to the bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import tf2ss

from hil.sim.disturbance import controllable_form

CASES = [
    ([1.0, 2.0], [1.0, 3.0, 2.0]),            # the paper's t/psi shape: strictly proper
    ([2.0, 1.0, 3.0], [1.0, 0.5, 2.0]),       # proper: the direct term is dropped
    ([1.0], [2.0, 1.0, 4.0, 3.0]),            # not monic
    ([0.0, 3.0, 1.0], [4.0, 1.0, 0.25, 2.0]),  # leading zero in the numerator
    ([1.0, 1.0], [1.0, 1.0]),                 # first order, proper
]


@pytest.mark.parametrize(("num", "den"), CASES)
def test_the_realization_is_tf2ss_to_the_bit(num: list[float], den: list[float]) -> None:
    a_ref, b_ref, c_ref, _ = tf2ss(num, den)
    a, b, c = controllable_form(num, den)
    np.testing.assert_array_equal(a, a_ref)
    np.testing.assert_array_equal(b, b_ref)
    np.testing.assert_array_equal(c, c_ref)


def test_an_improper_filter_is_refused() -> None:
    with pytest.raises(ValueError, match="improper"):
        controllable_form([1.0, 0.0, 0.0], [1.0, 1.0])
