"""The embedded default data set: a simulated chirp campaign faithful to the paper's identification flights.

The paper's own flight data is not public. ``paper_flights`` flies the nonlinear simulator
(:mod:`quadhinf.sim`) the way the paper flew the real vehicle (section 2.4): periodic chirps programmed on
board, 0.05..5 Hz, 5..11 deg, one axis at a time with the other held at zero, 8 pitch and 9 roll flights. Every
flight is a different day with the same airframe: battery charge and sag, payload placement (inertia, centre
of gravity), motor wear (rotor time constants) and light wind all differ, so models identified per flight
spread as the paper's did.
"""

from __future__ import annotations

import numbers

import numpy as np

from quadhinf._validate import as_axis, as_positive
from quadhinf.experiment import Experiment
from quadhinf.sim.flight import Airframe, coupling, simulate_flight

__all__ = ["paper_flights", "periodic_chirp", "coupling", "N_FLIGHTS", "F_MIN_HZ", "F_MAX_HZ"]

#: Number of identification flights per axis in the paper.
N_FLIGHTS = {"pitch": 8, "roll": 9}
#: Excitation band of the chirps (Hz).
F_MIN_HZ, F_MAX_HZ = 0.05, 5.0
#: Amplitude range across the flights (deg).
AMPLITUDE_DEG = (5.0, 11.0)


def periodic_chirp(
    amplitude: float, *, fs: float = 500.0, sweep: float = 30.0, periods: int = 3,
    f_min_hz: float = F_MIN_HZ, f_max_hz: float = F_MAX_HZ,
) -> np.ndarray:
    """A periodic logarithmic up-and-down chirp of ``amplitude`` (rad), sampled at ``fs`` (Hz).

    One period of ``sweep`` seconds goes ``f_min_hz`` -> ``f_max_hz`` and back again, so the instantaneous
    frequency is continuous across periods; the period is adjusted (by at most one low-frequency cycle) so
    that each half holds a whole number of cycles, which makes the signal exactly periodic and smooth at the
    joins. Returns ``periods`` periods.
    """
    amplitude = as_positive("amplitude", amplitude)
    fs = as_positive("fs", fs)
    sweep = as_positive("sweep", sweep)
    f_min_hz = as_positive("f_min_hz", f_min_hz)
    f_max_hz = as_positive("f_max_hz", f_max_hz)
    if f_max_hz <= f_min_hz or f_max_hz >= fs / 2:
        raise ValueError(f"need f_min_hz < f_max_hz < fs/2, got {f_min_hz}, {f_max_hz}, fs={fs}")
    if isinstance(periods, bool) or not isinstance(periods, numbers.Integral) or periods < 1:
        raise ValueError(f"periods must be a positive integer, got {periods!r}")
    ln_k = np.log(f_max_hz / f_min_hz)
    sweep = sweep / 2  # one way
    # cycles in one sweep: f_min T (k - 1) / ln k; round to an integer by adjusting T
    cycles = max(1, round(f_min_hz * sweep * (f_max_hz / f_min_hz - 1) / ln_k))
    sweep = cycles * ln_k / (f_min_hz * (f_max_hz / f_min_hz - 1))
    n_half = int(round(sweep * fs))
    tau = np.arange(n_half + 1) / n_half * sweep
    up = 2 * np.pi * f_min_hz * sweep / ln_k * (np.exp(ln_k * tau / sweep) - 1)  # phase 0 .. 2 pi cycles
    # down sweep: the up sweep mirrored in time, its phase continuing from 2 pi cycles to 4 pi cycles
    down = 2 * up[-1] - up[::-1]
    phase = np.concatenate([up[:-1], down[:-1]])
    one = np.sin(phase)
    return amplitude * np.tile(one, periods)


def _flight_airframe(rng: np.random.Generator, duration: float, axis: str, pid: bool) -> tuple[Airframe, dict]:
    """One flight's airframe: the default one with this day's battery, payload, motors and wind; ``pid`` adds
    a slow integral term to the inner loop of ``axis`` (the paper flew "under a PD/PID inner loop")."""
    base = Airframe()
    charge = rng.uniform(0.96, 1.02)  # thrust at take-off relative to nominal
    sag = rng.uniform(0.02, 0.08)  # fraction of thrust factor lost by the end of the flight
    inertia = tuple(i * rng.uniform(0.75, 1.25) for i in base.inertia)
    motor_wear = rng.uniform(0.75, 1.25)
    rotor_pole = tuple(p * motor_wear * rng.uniform(0.96, 1.04) for p in base.rotor_pole)
    cog = tuple(rng.uniform(-0.25e-3, 0.25e-3, size=2))  # the paper balanced the CoG onto the cross
    wind_mean = tuple(rng.uniform(-0.5e-3, 0.5e-3, size=2))
    wind_std = rng.uniform(0.3e-3, 1.2e-3)
    wind_tau = rng.uniform(0.3, 1.0)
    # PID flights: integral zero at -ki / (kp kr) in 0.3..1 rad/s, a slow pole-zero pair (the paper's zeros in
    # [-1, 1] next to poles) that lifts the low-frequency gain towards 1.
    kp, kr = getattr(base, f"{axis}_kp"), getattr(base, f"{axis}_kr")
    integral_zero = float(rng.uniform(0.5, 1.0)) if pid else 0.0
    p = base.replace(
        **{f"{axis}_ki": integral_zero * kp * kr},
        max_total_thrust=base.max_total_thrust * charge,
        thrust_drift=sag / duration,
        inertia=inertia,
        rotor_pole=rotor_pole,
        cog_offset=cog,
        wind_mean=wind_mean,
        wind_std=wind_std,
        wind_tau=wind_tau,
    )
    variation = {
        "charge": charge, "battery_sag": sag, "inertia_scale": tuple(np.divide(inertia, base.inertia)),
        "rotor_pole_scale": tuple(np.divide(rotor_pole, base.rotor_pole)), "cog_offset_m": cog,
        "wind_mean_nm": wind_mean, "wind_std_nm": wind_std, "wind_tau_s": wind_tau,
        "inner_loop": "PID" if pid else "PD", "integral_zero_rad_s": integral_zero,
    }
    return p, variation


def paper_flights(axis: str, *, seed: int = 0) -> list[Experiment]:
    """The embedded identification campaign: 8 pitch or 9 roll chirp flights of the nonlinear simulator.

    Each flight is a periodic log chirp (0.05..5 Hz, 2-3 periods of a 30-40 s up/down sweep) on ``axis`` with
    the other axis held at zero, amplitudes spread evenly over 5..11 deg across the flights, flown by the
    paper-matched airframe with its own variation (battery charge and sag, inertia, centre-of-gravity offset,
    rotor time constants, light wind; IMU noise on). A third of the flights use a PID instead of the PD inner
    loop (a slow integral, as the paper's "PD/PID inner loop"), the rest the paper-matched PD. Sampled at
    500 Hz. ``meta`` has the variation, the chirp settings, the other axis' response and the measured
    ``coupling``. Deterministic per ``seed``.
    """
    axis = as_axis(axis)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    n = N_FLIGHTS[axis]
    rng = np.random.default_rng([int(seed), 0 if axis == "pitch" else 1])
    amplitudes = np.linspace(*AMPLITUDE_DEG, n)
    order = rng.permutation(n)  # flights are not flown in amplitude order
    pid = set(rng.choice(n, size=n // 3, replace=False).tolist())  # a third flown with a PID inner loop
    flights = []
    for i in range(n):
        amp = float(amplitudes[order[i]])
        sweep = float(rng.uniform(30.0, 40.0))
        periods = int(rng.integers(2, 4))
        ref = periodic_chirp(np.radians(amp), sweep=sweep, periods=periods)
        duration = ref.size / 500.0
        params, variation = _flight_airframe(rng, duration, axis, i in pid)
        e = simulate_flight(ref, axis=axis, params=params, seed=int(rng.integers(0, 2**63 - 1)),
                            name=f"{axis}-{i + 1}")
        meta = dict(e.meta)
        meta.update(
            source="quadhinf.datasets.paper_flights", campaign_seed=int(seed), flight=i + 1,
            amplitude_deg=amp, f_min_hz=F_MIN_HZ, f_max_hz=F_MAX_HZ, sweep_s=len(ref) / periods / 500.0,
            periods=periods, variation=variation,
        )
        flights.append(Experiment(e.t, e.reference, e.output, axis=axis, input=e.input, name=e.name, meta=meta))
    return flights
