"""Benchmark: a 60 s flight of the compiled nonlinear simulator against the same model in numpy / scipy.

Run by hand: ``python bench/bench_sim.py``. Prints the Rust time for 60 s of flight (target: well under
50 ms) and the time per simulated second of (a) the same fixed-step RK4 scheme written in numpy and (b) scipy's
``solve_ivp`` (RK45, restarted at every 500 Hz controller tick because of the zero-order hold), both measured
here on shorter flights and scaled per simulated second, plus how closely they agree with the Rust result.
On a shared machine the CPU time (process time, single thread) is the steadier figure; the ratios use wall
time of both sides measured in the same run.
"""

from __future__ import annotations

import time

import numpy as np
from quadhinf.sim import Airframe, simulate_flight
from scipy.integrate import solve_ivp

G = 9.80665


def _deriv(x, u, p: Airframe, b):
    ixx, iyy, izz = p.inertia
    w = x[6:10]
    thrust = b * w * w
    total = thrust.sum()
    arm = p.arm_length
    dx, dy = p.cog_offset
    tau_x = arm * (thrust[1] - thrust[3]) + dy * total
    tau_y = arm * (thrust[2] - thrust[0]) - dx * total
    tau_z = p.drag_factor * (w[0] ** 2 + w[2] ** 2 - w[1] ** 2 - w[3] ** 2)
    w_r = w[0] + w[2] - w[1] - w[3]
    dphi, dth, dpsi = x[3], x[4], x[5]
    d = np.empty(10)
    d[0:3] = x[3:6]
    d[3] = (p.rotor_inertia * dth * w_r + (iyy - izz) * dpsi * dth + tau_x) / ixx
    d[4] = (-p.rotor_inertia * dphi * w_r + (izz - ixx) * dpsi * dphi + tau_y) / iyy
    d[5] = (tau_z + (ixx - iyy) * dth * dphi) / izz
    d[6:10] = np.asarray(p.rotor_pole) * (p.omega_max * u - w)
    return d


def _controller(x, r_roll, r_pitch, p: Airframe, b):
    """Noise-free PD inner loop, altitude hold and mixer (the same as the core's tick)."""
    v_r = p.roll_kp * (p.roll_kr * r_roll - x[0]) - p.roll_kd * x[3]
    v_p = p.pitch_kp * (p.pitch_kr * r_pitch - x[1]) - p.pitch_kd * x[4]
    v_y = -p.yaw_kp * x[2] - p.yaw_kd * x[5]
    tilt = max(np.cos(x[0]) * np.cos(x[1]), 0.5)
    hover = np.sqrt(p.mass * G / (4 * b * tilt)) / p.omega_max
    u = np.array([hover - v_p + v_y, hover + v_r - v_y, hover + v_p + v_y, hover - v_r - v_y])
    return np.clip(u, p.u_min, p.u_max)


def _x0(p: Airframe):
    x = np.zeros(10)
    x[6:10] = p.hover_command * p.omega_max
    return x


def numpy_rk4(ref_pitch, p: Airframe):
    """Same fixed-step RK4 at the internal rate, in numpy; returns the true pitch at each tick."""
    b = p.thrust_factor
    h = 1.0 / p.internal_rate
    m = int(round(p.internal_rate / p.control_rate))
    x = _x0(p)
    out = np.empty(ref_pitch.size)
    for k, r in enumerate(ref_pitch):
        out[k] = x[1]
        u = _controller(x, 0.0, r, p, b)
        for _ in range(m):
            k1 = _deriv(x, u, p, b)
            k2 = _deriv(x + 0.5 * h * k1, u, p, b)
            k3 = _deriv(x + 0.5 * h * k2, u, p, b)
            k4 = _deriv(x + h * k3, u, p, b)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out


def scipy_ivp(ref_pitch, p: Airframe):
    """solve_ivp (RK45) restarted at every controller tick; returns the true pitch at each tick."""
    b = p.thrust_factor
    ts = 1.0 / p.control_rate
    x = _x0(p)
    out = np.empty(ref_pitch.size)
    for k, r in enumerate(ref_pitch):
        out[k] = x[1]
        u = _controller(x, 0.0, r, p, b)
        sol = solve_ivp(lambda _t, y, u=u: _deriv(y, u, p, b), (0.0, ts), x, rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
    return out


def main() -> None:
    p = Airframe(angle_noise=0.0, gyro_noise=0.0)
    fs = p.control_rate
    t = np.arange(int(60 * fs)) / fs
    ref = np.radians(10) * np.sin(2 * np.pi * (0.05 * t + (5 - 0.05) / 120 * t**2))

    simulate_flight(ref[:1000], params=p)  # warm-up
    best = best_cpu = np.inf
    for _ in range(7):
        t0, c0 = time.perf_counter(), time.process_time()
        e = simulate_flight(ref, params=p)
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    print(f"quadhinf (Rust RK4 at {p.internal_rate:.0f} Hz): 60 s flight in {best * 1e3:.1f} ms wall, "
          f"{best_cpu * 1e3:.1f} ms CPU ({60 / best:.0f}x real time; target well under 50 ms)")

    n_np = int(3 * fs)
    t0 = time.perf_counter()
    y_np = numpy_rk4(ref[:n_np], p)
    per_s_np = (time.perf_counter() - t0) / 3.0
    dev_np = np.max(np.abs(y_np - e.meta["true_output"][:n_np]))
    print(f"numpy RK4 (same scheme): {per_s_np * 1e3:.0f} ms per simulated s -> 60 s in {per_s_np * 60:.1f} s, "
          f"ratio {per_s_np * 60 / best:.0f}x; max |pitch difference| {dev_np:.1e} rad")

    n_ivp = int(1 * fs)
    t0 = time.perf_counter()
    y_ivp = scipy_ivp(ref[:n_ivp], p)
    per_s_ivp = time.perf_counter() - t0
    dev_ivp = np.max(np.abs(y_ivp - e.meta["true_output"][:n_ivp]))
    print(f"scipy solve_ivp per tick: {per_s_ivp * 1e3:.0f} ms per simulated s -> 60 s in {per_s_ivp * 60:.1f} s, "
          f"ratio {per_s_ivp * 60 / best:.0f}x; max |pitch difference| {dev_ivp:.1e} rad")


if __name__ == "__main__":
    main()
