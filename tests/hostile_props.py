"""Property-based hostile input for the public API (hypothesis), run by ``test_hostile.py`` inside child processes
with a memory and time limit: every call either returns a sane result or raises ValueError/TypeError - never
another exception, a hang, an abort or a silently non-finite number.

Each ``prop_*`` function is a complete hypothesis test (call it to run all its examples).
"""

from __future__ import annotations

import warnings

import control as ct
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

CLEAN = (ValueError, TypeError)
SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck))

# Numbers a careless script produces: ordinary values, extremes, NaN and inf.
hostile_float = st.one_of(
    st.floats(-10.0, 10.0),
    st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 1e39, 5e-324, np.nan, np.inf, -np.inf]),
    st.floats(allow_nan=True, allow_infinity=True),
)
hostile_int = st.one_of(st.integers(-3, 50), st.sampled_from([0, -1, 2**31, 2**62, 2**63, 2**64, -2**64, 10**12]))
hostile_scalar = st.one_of(hostile_float, hostile_int, st.sampled_from(["x", None, True, 1j, [1.0], (1, 2)]))


def _coeffs(min_size=1, max_size=5):
    return st.lists(hostile_float, min_size=min_size, max_size=max_size)


def _clean(fn, *args, **kwargs):
    """fn(...) or None when it raised a clean error; anything else propagates (and fails the property)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return fn(*args, **kwargs)
        except CLEAN:
            return None


@st.composite
def arrays(draw, n=None):
    """1-D-ish arrays of hostile shapes, dtypes and values."""
    size = n if n is not None else draw(st.integers(0, 300))
    kind = draw(st.sampled_from(["float", "float32", "int", "complex", "nan", "huge", "2d", "list", "bool"]))
    base = np.asarray(draw(st.lists(st.floats(-1e3, 1e3), min_size=size, max_size=size)), dtype=float)
    if kind == "float32":
        return base.astype(np.float32)
    if kind == "int":
        return base.astype(np.int64)
    if kind == "complex":
        return base + 1j * base[::-1]
    if kind == "nan" and size:
        base[draw(st.integers(0, size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    if kind == "huge":
        return base * 1e306
    if kind == "2d" and size:
        return np.tile(base, (2, 1))
    if kind == "list":
        return base.tolist()
    if kind == "bool":
        return base > 0
    return base


# -------------------------------------------------------------------------------------------------- properties

@SETTINGS
@given(n=st.integers(0, 400), data=st.data())
def prop_experiment(n, data):
    import quadhinf as qh

    t = data.draw(st.one_of(st.just(np.arange(n) * 0.01), arrays(n)))
    r, y = data.draw(arrays(n)), data.draw(arrays(n))
    keep = np.array(r, copy=True) if isinstance(r, np.ndarray) else None
    e = _clean(qh.Experiment, t, r, y, axis=data.draw(st.sampled_from(["pitch", "roll", "yaw", 3])))
    if e is None:
        return
    for arr in (e.t, e.reference, e.output):
        assert arr.dtype == np.float64 and np.all(np.isfinite(arr)) and not arr.flags.writeable
    assert not np.iscomplexobj(r)
    if keep is not None:
        assert not np.shares_memory(e.reference, r)
        np.testing.assert_array_equal(r, keep)


@SETTINGS
@given(num=_coeffs(), den=_coeffs(1, 6), dt=st.one_of(st.sampled_from([1e-3, 0.01, True, 0, 1e-300]), hostile_float),
       precision=st.sampled_from(["f64", "f32", "f16"]), lo=hostile_float, data=st.data())
def prop_controller(num, den, dt, precision, lo, data):
    from quadhinf import runtime

    K = _clean(ct.tf, num, den, dt)
    if K is None:
        return
    k = _clean(runtime.Controller, K, u_min=min(lo, 0.0) if np.isfinite(lo) else lo, precision=precision)
    if k is None:
        return
    e = data.draw(arrays(data.draw(st.integers(0, 200))))
    u = _clean(k.run, e, np.zeros(np.shape(e)[-1] if np.ndim(e) else 0))
    if u is not None:
        assert np.all(np.isfinite(u))


@SETTINGS
@given(n=hostile_int, horizon=hostile_float, keep=hostile_int, seed=hostile_int,
       corner=st.one_of(st.tuples(hostile_float, hostile_float), st.sampled_from([(1,), (), "ab", None])),
       disturbance=hostile_float, noise=hostile_float)
def prop_monte_carlo(n, horizon, keep, seed, corner, disturbance, noise):
    from quadhinf import sim

    G = ct.tf([100.0], [1.0, 10.0, 100.0])
    W = ct.tf([0.2], [1.0])
    Kd = ct.sample_system(ct.tf([2.0, 20.0], [1.0, 0.0]), 1e-3, "tustin")
    # keep valid campaigns small (the property is about the refusals; the runs themselves are tested elsewhere)
    if isinstance(n, int) and 0 < n <= 50 and isinstance(horizon, float) and 0 < horizon:
        horizon = min(horizon, 0.5)
    elif isinstance(n, int) and n > 50 and isinstance(horizon, float) and 0 < horizon < 1e6:
        horizon = 1e9  # valid-looking n with an absurd horizon: must be refused
    r = _clean(sim.monte_carlo, G, W, Kd, n=n, horizon=horizon, keep=keep, seed=seed, corner=corner,
               disturbance=disturbance, noise=noise)
    if r is not None:
        assert r.n == n
        assert len(r.traces) == min(max(keep, 0), n)


@SETTINGS
@given(ref=arrays(), fs=hostile_float, seed=hostile_int)
def prop_simulate_flight(ref, fs, seed):
    from quadhinf import sim

    if isinstance(fs, float) and np.isfinite(fs) and fs > 50:
        fs = max(fs, 5e3)  # keep the valid flights short (< 0.1 s for 300 samples)
    e = _clean(sim.simulate_flight, ref, fs=fs, seed=seed, noise=False)
    if e is not None:
        assert np.all(np.isfinite(e.output))


# Entries from 1e-300 to 1e300 (and NaN/inf): the norm's balancing used to loop forever once squared norms
# overflowed (1e78 and up).
@SETTINGS
@given(a=st.lists(hostile_float, min_size=1, max_size=9), b=_coeffs(1, 3), c=_coeffs(1, 3), d=hostile_float,
       scale=st.sampled_from([1.0, 1e-6, 1e6, 1e78, 1e150]))
def prop_hinfnorm(a, b, c, d, scale):
    from quadhinf import analysis

    n = int(np.sqrt(len(a)))
    A = np.asarray(a[: n * n]).reshape(n, n) * scale
    B = np.resize(np.asarray(b), (n, 1))
    C = np.resize(np.asarray(c), (1, n))
    sys = _clean(ct.ss, A, B, C, [[d]])
    if sys is None:
        return
    v = _clean(analysis.hinfnorm, sys)
    if v is not None:
        v = float(np.asarray(v).ravel()[0]) if np.ndim(v) else float(v)
        assert v >= 0 or np.isinf(v)


@SETTINGS
@given(num=_coeffs(1, 4), den=_coeffs(1, 5), dt=hostile_float,
       method=st.sampled_from(["tustin", "zoh", "foh", "matched", "bogus", 3]))
def prop_discretize(num, den, dt, method):
    from quadhinf import design

    K = _clean(ct.tf, num, den)
    if K is None:
        return
    Kd = _clean(design.discretize, K, dt=dt, method=method)
    if Kd is not None:
        assert Kd.dt == dt
        for m in (Kd.A, Kd.B, Kd.C, Kd.D):
            assert np.all(np.isfinite(m))


@SETTINGS
@given(models=st.lists(st.tuples(_coeffs(1, 2), _coeffs(2, 4)), min_size=1, max_size=4),
       order=st.one_of(st.integers(-1, 4), st.sampled_from([1.5, "2", None])))
def prop_uncertainty(models, order):
    from quadhinf import ident, uncertainty

    tfs = [_clean(ct.tf, n, d) for n, d in models]
    tfs = [t for t in tfs if t is not None]
    if not tfs:
        return
    sel = _clean(ident.select_nominal, tfs)
    if sel is None:
        return
    i, G0 = sel
    assert 0 <= i < len(tfs)
    assert all(np.all(np.isfinite(np.asarray(c, dtype=float))) for c in (G0.num[0][0], G0.den[0][0]))
    W = _clean(uncertainty.cover, tfs, G0, order=order, omega=np.logspace(-1, 2, 40))
    if W is not None:
        assert np.all(np.real(W.poles()) < 0)


@SETTINGS
@given(n_poles=hostile_scalar, n_zeros=hostile_scalar, size=st.integers(0, 40), data=st.data())
def prop_fit_frequency_response(n_poles, n_zeros, size, data):
    from quadhinf import ident

    omega = data.draw(st.one_of(st.just(np.logspace(-1, 2, size)), arrays(size)))
    resp = 1.0 / (1j * np.logspace(-1, 2, size) + 1.0)
    out = _clean(ident.fit_frequency_response, omega, resp, n_poles=n_poles, n_zeros=n_zeros)
    if out is not None:
        G, _ = out
        assert len(np.atleast_1d(G.den[0][0])) - 1 == n_poles


@SETTINGS
@given(fmin=st.one_of(st.none(), hostile_scalar), fmax=st.one_of(st.none(), hostile_scalar),
       max_delay=hostile_float)
def prop_frf_and_delay(fmin, fmax, max_delay):
    from quadhinf import ident

    e = _flight()
    frf = _clean(ident.estimate_frf, e, fmin_hz=fmin, fmax_hz=fmax)
    if frf is None:
        return
    assert np.all(np.isfinite(frf.response))
    d = _clean(ident.estimate_delay, frf, max_delay=max_delay)
    if d is not None:
        assert 0 <= d.delay <= max_delay


_FLIGHT = []


def _flight():
    if not _FLIGHT:
        from quadhinf import datasets

        _FLIGHT.append(datasets.paper_flights("pitch", seed=0)[0])
    return _FLIGHT[0]


# The shared logs beside the repository (found as every test finds them).
from shared_logs import LOGS as _LOGS  # noqa: E402

_LOG_FILES = ("px4_testflight1.ulg", "ardupilot_erle_brain3.BIN")


@settings(max_examples=12, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
@given(which=st.sampled_from(_LOG_FILES), how=st.sampled_from(["flip", "zero", "truncate", "garbage"]),
       where=st.floats(0.0, 1.0), span=st.integers(1, 200_000), axis=st.sampled_from(["pitch", "roll"]))
def prop_corrupted_logs(which, how, where, span, axis):
    import tempfile

    from quadhinf import io

    src = _LOGS / which
    if not src.is_file():
        return  # the shared logs are not on this machine
    data = bytearray(src.read_bytes())
    at = int(where * (len(data) - 1))
    if how == "flip":
        data[at] ^= 1 << (span % 8)
    elif how == "zero":
        data[at:at + span] = bytes(min(span, len(data) - at))
    elif how == "truncate":
        del data[at:]
    else:
        data[at:at + span] = np.random.default_rng(span).integers(0, 256, min(span, len(data) - at),
                                                                  dtype=np.uint8).tobytes()
    with tempfile.TemporaryDirectory() as d:
        path = __import__("pathlib").Path(d) / which
        path.write_bytes(bytes(data))
        reader = io.read_ulog if which.endswith(".ulg") else io.read_dataflash
        e = _clean(reader, path, axis)
        if e is not None:
            assert np.all(np.isfinite(e.output)) and np.all(np.diff(e.t) > 0)
