"""The embedded chirp campaign."""

import numpy as np
import pytest
from quadhinf import Experiment
from quadhinf.datasets import N_FLIGHTS, paper_flights, periodic_chirp


@pytest.fixture(scope="module")
def pitch():
    return paper_flights("pitch")


@pytest.fixture(scope="module")
def roll():
    return paper_flights("roll")


def test_counts_and_types(pitch, roll):
    assert len(pitch) == N_FLIGHTS["pitch"] == 8
    assert len(roll) == N_FLIGHTS["roll"] == 9
    for e in pitch + roll:
        assert isinstance(e, Experiment) and e.fs == pytest.approx(500.0)
        assert e.input is not None
    assert {e.axis for e in pitch} == {"pitch"} and {e.axis for e in roll} == {"roll"}


def test_deterministic_per_seed(pitch):
    again = paper_flights("pitch", seed=0)
    assert all(np.array_equal(a.output, b.output) for a, b in zip(pitch, again, strict=True))
    other = paper_flights("pitch", seed=1)
    assert not np.array_equal(pitch[0].output, other[0].output)


def test_reference_energy_in_band(pitch, roll):
    for e in pitch + roll:
        spec = np.abs(np.fft.rfft(e.reference)) ** 2
        f = np.fft.rfftfreq(len(e), e.dt)
        frac = spec[(f >= 0.05) & (f <= 5.0)].sum() / spec.sum()
        assert frac > 0.95, f"{e.name}: only {frac:.1%} of the reference energy lies in 0.05..5 Hz"
        # both ends of the band are excited, not just the middle
        assert spec[(f >= 0.05) & (f < 0.1)].sum() > 0.01 * spec.sum()
        assert spec[(f > 2.5) & (f <= 5.0)].sum() > 0.01 * spec.sum()


def test_amplitudes_span_5_to_11_deg(pitch, roll):
    for flights in (pitch, roll):
        amps = np.array([np.degrees(np.max(np.abs(e.reference))) for e in flights])
        assert amps.min() == pytest.approx(5.0, abs=0.05)
        assert amps.max() == pytest.approx(11.0, abs=0.05)
        assert np.all((amps > 4.95) & (amps < 11.05))


def test_other_axis_held_at_zero_and_coupling_small(pitch):
    for e in pitch:
        assert np.all(e.meta["other_reference"] == 0.0)
        assert 0.0 < e.meta["coupling"] < 0.25


def test_flights_differ_and_track(pitch):
    drifts = {e.meta["variation"]["battery_sag"] for e in pitch}
    assert len(drifts) == len(pitch)
    assert {e.meta["variation"]["inner_loop"] for e in pitch} == {"PD", "PID"}
    for e in pitch:
        assert np.corrcoef(e.reference, e.output)[0, 1] > 0.5


def test_periodic_chirp_is_periodic():
    r = periodic_chirp(0.1, sweep=20.0, periods=2)
    half = r.size // 2
    assert np.allclose(r[:half], r[half:])
    assert np.max(np.abs(np.diff(r))) < 0.1 * 2 * np.pi * 5.0 / 500.0 * 1.01  # smooth: no jumps at the joins


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda: paper_flights("yaw"), ValueError, "axis"),
        (lambda: paper_flights("pitch", seed=-2), ValueError, "seed"),
        (lambda: periodic_chirp(0.1, periods=0), ValueError, "periods"),
        (lambda: periodic_chirp(0.1, f_max_hz=300.0), ValueError, "f_max_hz"),
        (lambda: periodic_chirp(-0.1), ValueError, "amplitude"),
    ],
)
def test_bad_input(call, exc, match):
    with pytest.raises(exc, match=match):
        call()
