"""Monte-Carlo runs of the closed loop in the compiled core: the discrete controller against the uncertain linear
plant G (1 + W Delta), or against the nonlinear attitude simulator with randomised airframes.

Scenario of every run (see ``quadcore::sim::monte_carlo``): unit-step reference at t = 0; an output disturbance
step of amplitude ``disturbance`` added to the plant output from t = ``disturbance_time`` (default horizon / 2;
step metrics are taken on [0, disturbance_time), or on the whole horizon without disturbance); uniform sensor
noise in [-noise, noise] on the measurement the controller sees; optional actuator limits ``u_limits`` (the
controller's anti-windup sees them). The plant is discretised exactly (zero-order hold through the matrix
exponential) at the controller's sample time.

Delta (``nominal=False``): per run, with equal probability a static gain g, a first-order all-pass
g (a - s)/(a + s) or a first-order low-pass g a/(s + a), g uniform in [-1, 1], corner a log-uniform in ``corner``
(rad/s): stable with ||Delta||inf = |g| <= 1. Each run draws from its own random sub-stream of (seed, run index),
so results are identical for a seed whatever the thread count or the Dask sharding.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys

import control as ct
import numpy as np

from quadhinf import _core
from quadhinf._lti import as_ss
from quadhinf._validate import as_finite, as_pair, as_seed, require_memory
from quadhinf.runtime import Controller, as_discrete_siso, ss_arrays

__all__ = ["DELTA_KINDS", "MonteCarloResult", "monte_carlo", "monte_carlo_nonlinear"]

#: Names of ``MonteCarloResult.delta_kind`` codes.
DELTA_KINDS = ("static", "allpass", "lowpass")
_METRICS = ("overshoot", "settling_time", "iae", "u_peak", "disturbance_peak")


@dataclasses.dataclass(repr=False)
class MonteCarloResult:
    """Per-run metrics of a Monte-Carlo campaign (arrays of length n, run order).

    ``overshoot`` (percent of the step), ``settling_time`` (s, 2 % band; inf when not settled in the window),
    ``iae`` (integral of |r - y| dt), ``u_peak`` (max |u|), ``disturbance_peak`` (max |y - r| after the
    disturbance), ``stable`` (bool; NaN metrics when False), the Delta draws (``delta_kind`` codes into
    ``DELTA_KINDS``, ``delta_gain``, ``delta_corner`` in rad/s, both float32; zero/ignored for nonlinear runs; a run
    is reproduced exactly by its seed and index, e.g. with ``keep``) and ``traces``:
    the first ``keep`` runs, each a dict of arrays ``t``, ``r``, ``y``, ``u`` (and its run ``index``).
    """

    overshoot: np.ndarray
    settling_time: np.ndarray
    iae: np.ndarray
    u_peak: np.ndarray
    disturbance_peak: np.ndarray
    stable: np.ndarray
    delta_kind: np.ndarray
    delta_gain: np.ndarray
    delta_corner: np.ndarray
    traces: list
    dt: float
    seed: int
    label: str = ""

    @property
    def n(self) -> int:
        return int(self.stable.size)

    def summary(self) -> dict:
        """Counts and, per metric, median / 95th percentile / max over the stable runs (NaN-free)."""
        ok = self.stable
        out: dict = {"n": self.n, "n_stable": int(ok.sum()), "n_unstable": int((~ok).sum()),
                     "stable_fraction": float(ok.mean()) if self.n else 0.0}
        for name in _METRICS:
            v = getattr(self, name)[ok]
            if v.size == 0:
                out[name] = {"median": None, "p95": None, "max": None}
            else:
                # "nearest": no interpolation, so a not-settled (inf) run never turns into inf - inf = NaN.
                out[name] = {"median": float(np.percentile(v, 50, method="nearest")),
                             "p95": float(np.percentile(v, 95, method="nearest")), "max": float(np.max(v))}
        return out

    def plot(self, *, axes=None, label: str | None = None):
        """Histograms of overshoot and settling time (stable runs) and the kept step responses; returns the axes."""
        import matplotlib.pyplot as plt

        if axes is None:
            _, axes = plt.subplots(1, 3, figsize=(13, 3.6))
        lab = label if label is not None else (self.label or None)
        ok = self.stable
        axes[0].hist(self.overshoot[ok], bins=40, alpha=0.6, label=lab)
        axes[0].set_xlabel("overshoot (%)")
        st = self.settling_time[ok]
        axes[1].hist(st[np.isfinite(st)], bins=40, alpha=0.6, label=lab)
        axes[1].set_xlabel("2 % settling time (s)")
        for tr in self.traces:
            axes[2].plot(tr["t"], tr["y"], lw=0.7)
        axes[2].set_xlabel("t (s)")
        axes[2].set_ylabel("y")
        if lab:
            axes[0].legend()
        return axes

    @classmethod
    def _from_parts(cls, parts: list[dict], dt: float, seed: int, label: str) -> MonteCarloResult:
        names = (*_METRICS, "stable", "delta_kind", "delta_gain", "delta_corner")
        # One part (local backend): keep the arrays as they come from the core, no copy (n = 1e6 -> ~60 MB).
        cols = {k: parts[0][k] if len(parts) == 1 else np.concatenate([p[k] for p in parts]) for k in names}
        traces = []
        for p in parts:
            for tr in p["traces"]:
                tr = dict(tr)
                tr["t"] = np.arange(tr["y"].size) * dt
                traces.append(tr)
        return cls(**cols, traces=traces, dt=dt, seed=seed, label=label)

    def __repr__(self) -> str:
        s = self.summary()

        def fmt(name):
            m = s[name]
            return "n/a" if m["median"] is None else f"{m['median']:.3g} / {m['p95']:.3g}"

        return (f"MonteCarloResult(n={s['n']}, stable={s['n_stable']}, overshoot % median/p95 {fmt('overshoot')}, "
                f"settling s {fmt('settling_time')}, u_peak {fmt('u_peak')})")


# ---------------------------------------------------------------------------------------------------- validation

def _int(name: str, v, *, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(v).__name__}")
    if v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return int(v)


def _real(name: str, v, *, positive: bool = False, non_negative: bool = False) -> float:
    x = as_finite(name, v)
    if positive and x <= 0:
        raise ValueError(f"{name} must be positive, got {x}")
    if non_negative and x < 0:
        raise ValueError(f"{name} must be non-negative, got {x}")
    return x


def _limits(u_limits, u_min=None, u_max=None) -> tuple[float, float] | None:
    """The actuator limits from ``u_min``/``u_max`` (the name every quadhinf function uses) or the API's pair
    ``u_limits``; giving both is an error."""
    if u_min is not None or u_max is not None:
        if u_limits is not None:
            raise ValueError("give the actuator limits as u_min/u_max or as u_limits, not both")
        lo = -math.inf if u_min is None else _real("u_min", u_min)
        hi = math.inf if u_max is None else _real("u_max", u_max)
        if lo >= hi:
            raise ValueError(f"u_min ({lo}) must be less than u_max ({hi})")
        return lo, hi
    if u_limits is None:
        return None
    try:
        lo, hi = u_limits
    except (TypeError, ValueError):
        raise TypeError("u_limits must be None or a pair (u_min, u_max)") from None
    lo, hi = _real("u_limits[0]", lo), _real("u_limits[1]", hi)
    if lo >= hi:
        raise ValueError(f"u_limits must satisfy u_min < u_max, got ({lo}, {hi})")
    return lo, hi


def _corner(corner) -> tuple[float, float]:
    lo, hi = as_pair("corner", corner)
    if not 0 < lo <= hi:
        raise ValueError(f"corner must be (min, max) rad/s with 0 < min <= max, got {corner!r}")
    return lo, hi


def _continuous(name: str, sys_) -> tuple:
    if not isinstance(sys_, (ct.TransferFunction, ct.StateSpace)):
        raise TypeError(f"{name} must be a control.TransferFunction or control.StateSpace, got {type(sys_).__name__}")
    return ss_arrays(as_ss(name, sys_, time="continuous", balance=False), name)


def _controller_arrays(K, u_limits: tuple[float, float] | None) -> tuple[tuple, tuple[float, float] | None]:
    """(a, b, c, d, dt) of the controller (a Controller or a discrete python-control system) and the actuator
    limits of the runs: a Controller's own output limits, unless ``u_limits`` says otherwise (a conflict is an
    error). The campaign steps the controller in float64, so an f32 Controller is refused rather than run in the
    wrong arithmetic."""
    if isinstance(K, Controller):
        if K.precision != "f64":
            raise ValueError(f"K is a Controller with precision={K.precision!r}, but Monte-Carlo runs step the "
                             "controller in float64; pass a Controller(..., precision='f64') or the model K.K")
        lo, hi = K.limits
        if math.isfinite(lo) or math.isfinite(hi):
            if u_limits is not None and u_limits != (lo, hi):
                raise ValueError(f"u_limits {u_limits} conflict with the Controller's own limits ({lo}, {hi}); "
                                 "give one of them")
            u_limits = (lo, hi)
        K = K.K
    sys_ = as_discrete_siso(K)
    a, b, c, d = ss_arrays(sys_)
    return (a, b, c, d, float(sys_.dt)), u_limits


#: Bytes per run of the result columns (five float64 metrics, stable and kind bytes, two float32 draws).
_RUN_BYTES = 5 * 8 + 1 + 1 + 2 * 4
#: Bytes per step of a kept trace (r, y, u from the core and the t axis added here, float64).
_TRACE_STEP_BYTES = 4 * 8


def _check_memory(n: int, keep: int, horizon: float, dt: float) -> None:
    """Refuse, before anything is allocated, a campaign whose results or kept traces do not fit in memory."""
    require_memory("n", n, float(n) * _RUN_BYTES, f"the per-run results of {n} runs")
    steps = round(horizon / dt)
    kept = min(keep, n)
    if kept:
        require_memory("keep", keep, float(kept) * steps * _TRACE_STEP_BYTES,
                       f"{kept} kept traces of {steps} steps each (horizon {horizon} s at dt {dt} s)")


def _progress(progress):
    if progress is True:
        def show(done, total):
            sys.stderr.write(f"\rmonte_carlo: {done}/{total} runs")
            if done >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        return show
    if progress is False or progress is None:
        return None
    if not callable(progress):
        raise TypeError("progress must be a bool or a callable(done, total)")
    return progress


# ---------------------------------------------------------------------------------------------------- shard runners

def _linear_shard(g, w, karr, settings: dict, options: dict, start: int, count: int, progress=None) -> dict:
    *model, kdt = karr
    k = _core.RuntimeController(tuple(model), kdt, -math.inf, math.inf)
    return _core.monte_carlo_linear(g, w, k, settings, n=count, start=start, progress=progress, **options)


def _nonlinear_shard(karr, settings: dict, options: dict, start: int, count: int, progress=None) -> dict:
    *model, kdt = karr
    k = _core.RuntimeController(tuple(model), kdt, -math.inf, math.inf)
    return _core.monte_carlo_nonlinear(k, settings, n=count, start=start, progress=progress, **options)


def _dispatch(fn, args: tuple, n: int, backend: str, client, n_shards, progress) -> list[dict]:
    if backend == "local":
        return [fn(*args, 0, n, progress)]
    if backend != "dask":
        raise ValueError(f"backend must be 'local' or 'dask', got {backend!r}")
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("backend='dask' needs dask.distributed: pip install 'quadhinf[distributed]'") from exc
    own = client is None
    cluster = None
    if own:
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        shards = _int("n_shards", n_shards, minimum=1) if n_shards is not None else min(n, 4 * workers)
        edges = np.linspace(0, n, shards + 1).round().astype(int)
        futures = [client.submit(fn, *args, int(s), int(e - s), pure=False)
                   for s, e in zip(edges[:-1], edges[1:], strict=True) if e > s]
        return client.gather(futures)
    finally:
        if own:
            client.close()
            cluster.close()


def _run_settings(*, horizon, dt, disturbance, disturbance_time, noise, seed: int, u_limits, u_min, u_max,
                  keep: int) -> dict:
    """The checked settings both kinds of run share (s; the actuator limits as :func:`_limits` reads them)."""
    return {
        "horizon": _real("horizon", horizon, positive=True),
        "dt": _real("dt", dt, positive=True),
        "disturbance": _real("disturbance", disturbance),
        "disturbance_time": None if disturbance_time is None else _real("disturbance_time", disturbance_time),
        "noise": _real("noise", noise, non_negative=True),
        "seed": seed,
        "u_limits": _limits(u_limits, u_min, u_max),
        "keep": keep,
    }


def _bind_controller(K, params: dict, n: int) -> tuple:
    """K's arrays for the runs of ``params`` (whose ``u_limits`` take K's own output limits where it has them),
    after checking its sample time against ``dt`` and the runs' memory against the budget."""
    karr, params["u_limits"] = _controller_arrays(K, params["u_limits"])
    if abs(karr[4] - params["dt"]) > 1e-9 * params["dt"]:
        raise ValueError(f"dt ({params['dt']}) does not match the controller's sample time K.dt ({karr[4]})")
    _check_memory(n, params["keep"], params["horizon"], params["dt"])
    return karr


# ---------------------------------------------------------------------------------------------------- public API

def monte_carlo(G, W, K, *, n: int, horizon: float = 2.0, dt: float = 1e-3, disturbance: float = 0.1,
                noise: float = 0.02, seed: int = 0, u_limits=None, keep: int = 0, nominal: bool = False,
                corner: tuple[float, float] = (1.0, 1000.0), backend: str = "local", client=None,
                n_shards: int | None = None, progress=False, label: str = "",
                disturbance_time: float | None = None, check_poles: bool = True, u_min: float | None = None,
                u_max: float | None = None) -> MonteCarloResult:
    """n closed-loop unit-step runs of G (1 + W Delta) under the discrete controller K (see the module doc).

    Parameters
    ----------
    G, W : continuous SISO python-control systems (nominal plant, strictly proper; multiplicative weight, stable).
    K : discrete controller (python-control system with ``dt``, or a ``quadhinf.runtime.Controller``, whose
        output limits become the actuator limits; only ``precision='f64'``, the arithmetic of the runs).
    n : number of runs (> 0). horizon, dt : s (dt must equal K.dt). disturbance : output step from
    ``disturbance_time`` (s, default horizon/2).
    noise : half-width of the uniform sensor noise. seed : int in [0, 2**64). u_min, u_max : actuator limits (as
    ``runtime.Controller`` and ``fmu.export_controller`` take them); ``u_limits`` : the same as a pair, or None.
    keep : number of runs whose traces are kept. nominal : Delta = 0 on every run.
    (n and keep x horizon / dt are checked against the available memory before anything is allocated.)
    corner : (min, max) corner frequency of the dynamic Delta draws (rad/s).
    backend : "local" (rayon threads) or "dask" (shards over ``client``, or a 2-worker LocalCluster).
    progress : True (stderr), False, or a callable(done, total) called between batches (local backend).
    check_poles : also require the closed-loop spectral radius < 1 (the default: a matrix-power certificate, the
        exact eigenvalues where it does not decide); False keeps only the bounded-trajectory test (|y| < 1e6).
    """
    n = _int("n", n, minimum=1)
    seed = as_seed(seed)
    keep = _int("keep", keep, minimum=0)
    settings = _run_settings(horizon=horizon, dt=dt, disturbance=disturbance, disturbance_time=disturbance_time,
                             noise=noise, seed=seed, u_limits=u_limits, u_min=u_min, u_max=u_max, keep=keep)
    options = {"nominal": bool(nominal), "check_poles": bool(check_poles), "corner": _corner(corner)}
    g = _continuous("G", G)
    w = _continuous("W", W)
    if np.any(np.real(ct.poles(W)) >= 0):
        raise ValueError("W must be stable (all poles in the open left half-plane)")
    karr = _bind_controller(K, settings, n)
    parts = _dispatch(_linear_shard, (g, w, karr, settings, options), n, backend, client, n_shards,
                      _progress(progress))
    return MonteCarloResult._from_parts(parts, settings["dt"], seed, label)


def monte_carlo_nonlinear(K, *, axis: str = "pitch", n: int, airframe=None, spread: float = 0.1, cog: float = 0.0,
                          step: float = 0.1, horizon: float = 2.0, dt: float = 1e-3, disturbance: float = 0.01,
                          noise: float = 0.002, seed: int = 0, u_limits=None, keep: int = 0, backend: str = "local",
                          client=None, n_shards: int | None = None, progress=False,
                          label: str = "", disturbance_time: float | None = None, u_min: float | None = None,
                          u_max: float | None = None) -> MonteCarloResult:
    """n runs of K in cascade with the nonlinear attitude simulator (K's output is the inner loop's angle
    reference on ``axis``), each on an airframe whose mass, inertias, arm length, rotor poles and maximum thrust are
    scaled by (1 + spread U[-1, 1]) and whose centre of gravity is offset by up to ``cog`` m.

    ``step`` is the reference step (rad); ``disturbance`` (rad) is added to the angle from horizon/2;
    ``noise`` (rad) is uniform noise added to the simulator's own IMU estimate. Defaults scale the paper's
    scenario (disturbance 0.1, noise 0.02 of a unit step) to a 0.1 rad step. Metrics are relative to ``step``.
    """
    from quadhinf._validate import as_axis

    n = _int("n", n, minimum=1)
    seed = as_seed(seed)
    keep = _int("keep", keep, minimum=0)
    if airframe is None:
        frame = None
    elif isinstance(airframe, dict):
        frame = dict(airframe)
    elif hasattr(airframe, "to_dict"):
        frame = airframe.to_dict()
    else:
        raise TypeError(f"airframe must be None, a dict or a quadhinf.sim.Airframe, got {type(airframe).__name__}")
    options = {
        "axis": as_axis(axis),
        "airframe": frame,
        "spread": _real("spread", spread, non_negative=True),
        "cog": _real("cog", cog, non_negative=True),
        "step": _real("step", step),
    }
    settings = _run_settings(horizon=horizon, dt=dt, disturbance=disturbance, disturbance_time=disturbance_time,
                             noise=noise, seed=seed, u_limits=u_limits, u_min=u_min, u_max=u_max, keep=keep)
    if options["spread"] >= 1:
        raise ValueError(f"spread must be < 1, got {options['spread']}")
    karr = _bind_controller(K, settings, n)
    parts = _dispatch(_nonlinear_shard, (karr, settings, options), n, backend, client, n_shards,
                      _progress(progress))
    return MonteCarloResult._from_parts(parts, settings["dt"], seed, label)
