"""The paper's section 4.2 comparison: H-inf, PID and mu-synthesis controllers judged by mu and in simulation.

For one axis: the RS and RP mu curves of the three controllers (paper Figs. 4.3/4.4) and their step responses
on the nominal and on a perturbed plant with an output disturbance step of 0.1 and uniform sensor noise up to
0.02 (Fig. 4.2), as matplotlib figures, plus a dict of findings. Run ``python -m quadhinf.analysis.compare``
to print the findings of both axes and write the figures (``--out DIR``).

The plant, the uncertainty weight, the PID gains and a come from the paper (``quadhinf.paper``); the H-inf and mu
controllers are designed here. The mu controller is designed twice: with the paper's weights (where no
controller reaches RP < 1, see docs/mu.md) and with the largest performance gain ``a`` for which D-K iteration
reaches RP < 1 (found by bisection, :func:`largest_rp_gain`).
"""

from __future__ import annotations

import control as ct
import numpy as np

from quadhinf import paper
from quadhinf._validate import as_axis
from quadhinf.analysis.mu import mu
from quadhinf.analysis.step import step_metrics
from quadhinf.design import mixsyn
from quadhinf.design.musyn import musyn

__all__ = ["compare", "controllers", "largest_rp_gain", "simulate", "plot_mu", "plot_steps"]

s = ct.tf("s")
#: Output disturbance step (rad) and the uniform sensor-noise bound (rad) of the paper's simulation test.
DISTURBANCE, NOISE = 0.1, 0.02
#: Time of the disturbance step (s) and simulation horizon (s).
T_DISTURBANCE, HORIZON = 1.5, 3.0
#: Perturbation used for the "uncertain system": Delta = all-pass (1 - s/20)/(1 + s/20), |Delta| = 1, which
#: shifts phase most near the 20 rad/s crossover region where the RS margins are smallest.
DELTA = (1 - s / 20.0) / (1 + s / 20.0)


def _pid(axis: str) -> ct.TransferFunction:
    kp, ki, kd = paper.PID_GAINS[axis]
    n = 100.0  # derivative filter (rad/s)
    return kp + ki / s + kd * n * s / (s + n)


def _hinf(G, W, Ws, Wu):
    """The H-inf mixed-sensitivity controller at the paper's weights and its optimal gamma."""
    d = mixsyn(G, Ws=Ws, Wu=Wu, W=W)
    return ct.ss(d.controller), d.gamma_opt


def largest_rp_gain(axis: str, *, a_lo: float = 0.3, a_hi: float | None = None, tol: float = 0.01,
                    omega=None, d_order: int = 2, max_iter: int = 4):
    """Largest performance gain ``a`` of the sensitivity weight for which D-K iteration reaches RP mu < 1.

    Bisection on ``a`` between ``a_lo`` (must reach RP < 1) and ``a_hi`` (default: the paper's a), to ``tol``.
    Returns ``(a, design)``; if the design at ``a_hi`` already reaches RP < 1, returns it.
    """
    axis = as_axis(axis)
    a_hi = paper.A_GAIN[axis] if a_hi is None else float(a_hi)
    G, W = paper.nominal_model(axis), paper.uncertainty_weight(axis)
    om = np.logspace(-3, 4, 200) if omega is None else omega

    def design(a):
        return musyn(G, Ws=paper.sensitivity_weight_corrected(a), Wu=paper.WU, W=W, d_order=d_order,
                     max_iter=max_iter, omega=om)

    top = design(a_hi)
    if top.mu["rp_peak"] < 1.0:
        return a_hi, top
    best = design(a_lo)
    if best.mu["rp_peak"] >= 1.0:
        raise ValueError(f"a_lo = {a_lo} does not reach RP < 1 either; lower it")
    lo, hi = a_lo, a_hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        d = design(mid)
        if d.mu["rp_peak"] < 1.0:
            lo, best = mid, d
        else:
            hi = mid
    return lo, best


def controllers(axis: str, *, a_rp: float | None = None, d_order: int = 2, max_iter: int = 4) -> dict:
    """The compared controllers of one axis: ``hinf``, ``pid``, ``mu`` (paper's weights) and ``mu_rp``
    (designed at ``a_rp``; searched by :func:`largest_rp_gain` when None). Values are dicts with ``K`` and
    design details."""
    axis = as_axis(axis)
    G, W = paper.nominal_model(axis), paper.uncertainty_weight(axis)
    a = paper.A_GAIN[axis]
    Ws = paper.sensitivity_weight_corrected(a)
    Kh, gopt = _hinf(G, W, Ws, paper.WU)
    dmu = musyn(G, Ws=Ws, Wu=paper.WU, W=W, d_order=d_order, max_iter=max_iter)
    if a_rp is None:
        a_rp, drp = largest_rp_gain(axis, d_order=d_order, max_iter=max_iter)
    else:
        drp = musyn(G, Ws=paper.sensitivity_weight_corrected(a_rp), Wu=paper.WU, W=W, d_order=d_order,
                    max_iter=max_iter)
    return {
        "hinf": {"K": Kh, "gamma_opt": gopt, "a": a},
        "pid": {"K": _pid(axis), "gains": paper.PID_GAINS[axis]},
        "mu": {"K": ct.ss(dmu.controller), "design": dmu, "a": a},
        "mu_rp": {"K": ct.ss(drp.controller), "design": drp, "a": a_rp},
    }


def simulate(G, K, *, delta=None, W=None, disturbance: float = DISTURBANCE, noise: float = NOISE,
             t_disturbance: float = T_DISTURBANCE, horizon: float = HORIZON, dt: float = 1e-3,
             seed: int = 0) -> dict:
    """Unit-step response of ``u = K (r - y - n)``, ``y = G (1 + W delta) u + d``: ``d`` a step of
    ``disturbance`` at ``t_disturbance`` (s), ``n`` uniform in [-noise, noise] (rad), sampled every ``dt`` (s).
    Returns ``t``, ``y``, ``u`` and the metrics of the same run without disturbance and noise."""
    Gp = G if delta is None else G * (1 + W * delta)
    P = ct.ss(Gp, inputs="u", outputs="yp")
    C = ct.ss(K, inputs="e", outputs="u")
    sum_y = ct.summing_junction(inputs=["yp", "d"], output="y")
    sum_e = ct.summing_junction(inputs=["r", "-y", "-n"], output="e")
    cl = ct.interconnect([P, C, sum_y, sum_e], inplist=["r", "d", "n"], outlist=["y", "u"])
    if np.max(np.real(cl.poles())) >= 0:
        raise ValueError("the closed loop is unstable for this plant")
    t = np.arange(0.0, horizon + dt / 2, dt)
    rng = np.random.default_rng(seed)
    r = np.ones_like(t)
    d = np.where(t >= t_disturbance, disturbance, 0.0)
    n = rng.uniform(-noise, noise, t.size)
    out = ct.forced_response(cl, t, np.vstack([r, d, n]))
    clean = ct.forced_response(cl, t, np.vstack([r, 0 * d, 0 * n]))
    yc = clean.outputs[0]
    m = step_metrics(t, yc)
    return {"t": t, "y": out.outputs[0], "u": out.outputs[1], "y_clean": yc,
            "overshoot": m["overshoot"], "settling_time": m["settling_time"]}


def compare(axis: str, *, a_rp: float | None = None, omega=None, seed: int = 0, d_order: int = 2,
            max_iter: int = 4) -> dict:
    """Run the comparison for one axis; returns ``findings`` (numbers), ``mu`` (curves per controller and
    weight set), ``steps`` (simulations) and ``controllers``."""
    axis = as_axis(axis)
    G, W = paper.nominal_model(axis), paper.uncertainty_weight(axis)
    om = np.logspace(-2, 3, 1000) if omega is None else omega
    ks = controllers(axis, a_rp=a_rp, d_order=d_order, max_iter=max_iter)
    a_paper, a_rp = paper.A_GAIN[axis], ks["mu_rp"]["a"]
    weights = {"paper": paper.sensitivity_weight_corrected(a_paper), "rp": paper.sensitivity_weight_corrected(a_rp)}
    curves, findings = {}, {"axis": axis, "a_paper": a_paper, "a_rp": a_rp,
                            "hinf_gamma_opt": ks["hinf"]["gamma_opt"]}
    for wname, Ws in weights.items():
        for name, c in ks.items():
            r = mu(G, W, c["K"], Ws=Ws, Wu=paper.WU, omega=om)
            curves[(wname, name)] = r
            findings[f"{name}_rp_peak_{wname}"] = r["rp_peak"]
            findings[f"{name}_rp_peak_omega_{wname}"] = r["rp_peak_omega"]
            if wname == "paper":
                findings[f"{name}_rs_peak"] = r["rs_peak"]
                findings[f"{name}_rs_peak_omega"] = r["rs_peak_omega"]
    steps = {}
    for name, c in ks.items():
        for case, delta in (("nominal", None), ("perturbed", DELTA)):
            sim = simulate(G, c["K"], delta=delta, W=W, seed=seed)
            steps[(case, name)] = sim
            findings[f"{name}_overshoot_{case}"] = sim["overshoot"]
            findings[f"{name}_settling_{case}"] = sim["settling_time"]
    for name in ("mu", "mu_rp"):
        d = ks[name]["design"]
        findings[f"{name}_order"] = d.order
        findings[f"{name}_history"] = [round(h["mu_peak"], 4) for h in d.history]
    return {"findings": findings, "mu": curves, "steps": steps, "controllers": ks, "omega": om}


_LABELS = {"hinf": "H-inf", "pid": "PID", "mu": "mu-synthesis (paper's a)", "mu_rp": "mu-synthesis (a for RP < 1)"}
_STYLES = {"hinf": "-", "pid": "--", "mu": "-.", "mu_rp": ":"}


def plot_mu(result: dict):
    """Figure with RS mu (left) and RP mu for the paper's weights and for the RP weights (right)."""
    import matplotlib.pyplot as plt

    f = result["findings"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), sharex=True)
    for name in _LABELS:
        r = result["mu"][("paper", name)]
        axes[0].semilogx(r["omega"], r["robust_stability"], _STYLES[name], label=_LABELS[name])
        axes[1].semilogx(r["omega"], r["robust_performance"], _STYLES[name], label=_LABELS[name])
        r = result["mu"][("rp", name)]
        axes[2].semilogx(r["omega"], r["robust_performance"], _STYLES[name], label=_LABELS[name])
    titles = ["Robust stability: mu = |W T|", f"Robust performance, a = {f['a_paper']:.2f} (paper)",
              f"Robust performance, a = {f['a_rp']:.3f}"]
    for ax, title in zip(axes, titles, strict=True):
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel("frequency (rad/s)")
        ax.set_ylabel("mu (upper bound)")
        ax.set_title(f"{f['axis']}: {title}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_steps(result: dict):
    """Figure with the step responses (disturbance 0.1 at 1.5 s, sensor noise up to 0.02) on the nominal and
    the perturbed plant."""
    import matplotlib.pyplot as plt

    f = result["findings"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, case in zip(axes, ("nominal", "perturbed"), strict=True):
        for name in _LABELS:
            sim = result["steps"][(case, name)]
            ax.plot(sim["t"], sim["y"], _STYLES[name], lw=1.0, label=_LABELS[name])
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{f['axis']} angle (rad, unit step reference)")
        plant = "nominal plant" if case == "nominal" else "perturbed plant G(1 + W Delta), Delta all-pass"
        ax.set_title(f"{f['axis']}: {plant}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def main(argv=None) -> None:
    import argparse
    import pathlib

    import matplotlib

    matplotlib.use("Agg")
    p = argparse.ArgumentParser(description="H-inf vs PID vs mu-synthesis by mu and in simulation")
    p.add_argument("--axis", choices=["pitch", "roll", "both"], default="both")
    p.add_argument("--out", default=None, help="directory for the figures (PNG)")
    args = p.parse_args(argv)
    for axis in (["pitch", "roll"] if args.axis == "both" else [args.axis]):
        res = compare(axis)
        for k, v in res["findings"].items():
            print(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}")
        if args.out:
            out = pathlib.Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            plot_mu(res).savefig(out / f"mu_{axis}.png", dpi=120)
            plot_steps(res).savefig(out / f"steps_{axis}.png", dpi=120)


if __name__ == "__main__":
    main()
