import numpy as np
import pytest
import quadhinf
from quadhinf import Experiment


def _exp(n=200, **kw):
    t = np.arange(n) * 0.002
    r = np.sin(2 * np.pi * t)
    return Experiment(t, r, 0.9 * r, axis="pitch", **kw)


def test_properties():
    e = _exp()
    assert e.dt == pytest.approx(0.002)
    assert e.fs == pytest.approx(500.0)
    assert e.duration == pytest.approx(199 * 0.002)
    assert "pitch" in repr(e)
    assert quadhinf.__version__


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(reference=[np.nan] + [0.0] * 199), ValueError, "reference"),
        (dict(output=np.zeros(199)), ValueError, "output"),
        (dict(t=np.r_[np.arange(100), np.arange(100)] * 0.002), ValueError, "increasing"),
        (dict(t=np.cumsum(np.r_[1.0, np.ones(99), 2 * np.ones(100)]) * 0.002), ValueError, "uniform"),
        (dict(axis="yaw"), ValueError, "axis"),
        (dict(axis=3), TypeError, "axis"),
        (dict(reference=np.zeros((200, 1))), ValueError, "1-D"),
        (dict(t=np.arange(10) * 0.1, reference=np.zeros(10), output=np.zeros(10)), ValueError, "64"),
        (dict(reference="abc"), TypeError, "reference"),
        (dict(output=np.r_[np.zeros(199), np.inf]), ValueError, "non-finite"),
    ],
)
def test_bad_input(kwargs, exc, match):
    t = np.arange(200) * 0.002
    base = dict(t=t, reference=np.sin(t), output=np.cos(t), axis="roll")
    base.update(kwargs)
    with pytest.raises(exc, match=match):
        Experiment(base.pop("t"), base.pop("reference"), base.pop("output"), **base)


def test_segment():
    e = _exp(1000)
    s = e.segment(0.5, 1.0)
    assert s.t[0] >= 0.5 and s.t[-1] <= 1.0
    with pytest.raises(ValueError, match="t0"):
        e.segment(1.0, 0.5)
