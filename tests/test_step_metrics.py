import control as ct
import numpy as np
import pytest
from quadhinf.analysis import step_metrics


def test_second_order_step_matches_closed_forms():
    zeta, wn = 0.5, 10.0
    T = ct.tf([wn**2], [1, 2 * zeta * wn, wn**2])
    t = np.linspace(0, 5, 50001)
    y = ct.step_response(T, t).outputs
    m = step_metrics(t, y)
    assert m["overshoot"] == pytest.approx(100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), rel=1e-4)
    assert m["peak_time"] == pytest.approx(np.pi / (wn * np.sqrt(1 - zeta**2)), abs=2e-4)
    assert m["steady_state_error"] == pytest.approx(0.0, abs=1e-6)
    # 2 % settling of this loop, by brute force on a finer criterion
    err = np.abs(y - y[-1])
    assert m["settling_time"] == pytest.approx(t[np.nonzero(err > 0.02)[0][-1] + 1], abs=2e-4)


def test_first_order_rise_time_and_gain_error():
    tau = 0.2
    t = np.linspace(0, 3, 30001)
    y = 0.8 * (1 - np.exp(-t / tau))
    m = step_metrics(t, y, reference=1.0)
    assert m["rise_time"] == pytest.approx(tau * np.log(9), rel=1e-3)
    assert m["overshoot"] == 0.0
    assert m["steady_state_error"] == pytest.approx(0.2, abs=1e-4)
    assert m["settling_time"] == pytest.approx(tau * np.log(50), rel=2e-3)


def test_negative_step_and_bad_input():
    t = np.linspace(0, 1, 101)
    m = step_metrics(t, -(1 - np.exp(-t / 0.05)), reference=-1.0)
    assert m["overshoot"] == 0.0 and m["rise_time"] > 0
    with pytest.raises(ValueError, match="same length"):
        step_metrics(t, t[:-1])
    with pytest.raises(ValueError, match="increasing"):
        step_metrics(t[::-1], t)
    with pytest.raises(ValueError, match="non-finite"):
        step_metrics(t, np.full_like(t, np.nan))


def test_metrics_are_a_record_with_mapping_access():
    t = np.linspace(0, 2, 2001)
    m = step_metrics(t, 1 - np.exp(-t / 0.1))
    assert m.settling_time == m["settling_time"]
    assert set(dict(m)) == {"overshoot", "settling_time", "rise_time", "steady_state_error", "peak", "peak_time",
                            "final_value"}
    assert "StepMetrics(overshoot=0" in repr(m)
    with pytest.raises(KeyError):
        m["nope"]
    with pytest.raises(AttributeError):
        m.overshoot = 1.0  # frozen
