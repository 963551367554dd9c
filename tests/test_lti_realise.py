"""quadhinf._lti.as_ss realises a transfer function once: a repeated conversion gives the same matrices as a fresh
python-control realisation, in a StateSpace of its own."""

import control as ct
import numpy as np
import pytest
from quadhinf import _lti


@pytest.mark.parametrize("tf", [ct.tf([2.0, 1.0], [1.0, 3.0, 2.0]), ct.tf([1.0, 0.5, 3.0], [2.0, 3.0, 1.0]),
                                ct.tf([1.0, 2.0], [1.0, 5.0], 0.01), ct.tf([5.0], [1.0])])
@pytest.mark.parametrize("balance", [True, False])
def test_repeated_conversion_equals_a_fresh_one(tf, balance):
    fresh = ct.ss(tf)
    fresh = _lti.balanced_realization(fresh) if balance else fresh
    first = _lti.as_ss("G", tf, balance=balance)
    first.A[...] = np.nan  # a caller changing its copy must not change what the next caller gets
    again = _lti.as_ss("G", tf, balance=balance)
    assert again is not first and again.dt == fresh.dt
    for m in "ABCD":
        np.testing.assert_array_equal(getattr(again, m), getattr(fresh, m))


def test_the_memo_is_bounded():
    for k in range(_lti._REALISATIONS_MAX + 10):
        _lti.as_ss("G", ct.tf([1.0], [1.0, 1.0 + k]))
    assert len(_lti._REALISATIONS) <= _lti._REALISATIONS_MAX
