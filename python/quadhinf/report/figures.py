"""The paper's figures, re-drawn from our own results: one function per figure, each returning a matplotlib Figure.

Every function takes a :class:`~quadhinf.report.pipeline.Results` and draws one panel column per axis (pitch, roll,
like the paper's sub-figures (a)/(b)). A panel whose data was not computed says so inside the panel, naming the stage,
instead of being left blank or filled with anything else. Matplotlib's Agg backend: no display needed.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import control as ct  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from quadhinf import ident, paper  # noqa: E402
from quadhinf._lti import freqresp  # noqa: E402
from quadhinf.report import loops  # noqa: E402

RAD2DEG = 180.0 / np.pi
#: Length (s) of the window of Fig. 2.8: the chirp's first sweep, where the curves can still be told apart.
FIT_WINDOW_S = 20.0
COLORS = {"hinf": "tab:blue", "hinf6": "tab:cyan", "hinf_1khz": "tab:purple", "pid": "tab:red", "mu": "tab:green",
          "pid_tuned": "tab:orange", "nominal": "tab:red", "paper": "k"}
LABELS = {"hinf": "H-inf (full order)", "hinf6": "H-inf reduced (6th)", "hinf_1khz": "H-inf 1 kHz discrete",
          "pid": "PID (paper's gains)", "pid_tuned": "PID tuned by hinfstruct", "mu": "mu-synthesis"}
# the 1 kHz controllers of the simulations (Fig. 4.2, Monte-Carlo)
LABELS_1KHZ = {"hinf": "H-inf, 6th order at 1 kHz", "pid": "PID (paper's gains) at 1 kHz",
               "pid_tuned": "PID tuned by hinfstruct at 1 kHz", "mu": "mu-synthesis at 1 kHz"}

plt.rcParams.update({"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 8.5,
                     "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 100})


def _width(n_axes: int) -> float:
    """Figure width (in): one column per axis, wide enough for the title when there is a single axis."""
    return max(9.0, 5.6 * n_axes + 0.6)


def _axes_of(results) -> list[str]:
    return list(results.axes)


def _grid(results, nrows: int = 1, *, height: float = 3.6, sharex: bool = False):
    axes = _axes_of(results)
    fig, ax = plt.subplots(nrows, len(axes), figsize=(_width(len(axes)), height * nrows + 0.6), squeeze=False,
                           sharex=sharex)
    return fig, ax, axes


def _missing(ax, results, axis: str, stages: tuple[str, ...], track: str | None = None, what: str = "") -> None:
    """Mark a panel whose data is missing with the stage that did not produce it."""
    reason = "not computed"
    for key in stages:
        rec = results.stage(key, axis, track) or results.stage(key, axis)
        if rec is None:
            reason = f"stage '{key}' was not run"
            break
        if rec.status != "ok":
            reason = f"stage '{key}' {rec.status}:\n{_wrap(rec.note)}"
            break
    ax.text(0.5, 0.5, f"{what or 'data'} not available\n{reason}", ha="center", va="center", transform=ax.transAxes,
            fontsize=9, color="0.35", wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)


def _panels(results, ax, get: Callable, stages: tuple[str, ...], track: str | None = None, what: str = ""):
    """``(column, axis, data)`` for each axis whose ``data = get(results.axes[axis])`` is not None; every panel of
    the other columns is marked missing (:func:`_missing`, naming ``stages``)."""
    for j, a in enumerate(_axes_of(results)):
        data = get(results.axes[a])
        if data is None:
            for i in range(ax.shape[0]):
                _missing(ax[i, j], results, a, stages, track, what=what)
            continue
        yield j, a, data


def _filled(record, field: str):
    """``record`` when it exists and its ``field`` is non-empty, else None (for :func:`_panels`)."""
    return record if record is not None and getattr(record, field) else None


def _wrap(text: str, width: int = 60) -> str:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if len(cur) + len(w) + 1 > width:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}".strip()
    lines.append(cur)
    return "\n".join(lines[:4])


def _thin(n: int, most: int = 8000) -> slice:
    """Every k-th sample so a long record draws with at most ``most`` points (drawing, not analysis)."""
    return slice(None, None, max(1, int(np.ceil(n / most))))


def _mag_db(sys, omega) -> np.ndarray:
    return 20 * np.log10(np.maximum(loops.magnitude(sys, omega), 1e-300))


def _finish(fig: Figure, title: str) -> Figure:
    """Title and margins fixed in inches (tight_layout costs ~1 s a figure on log axes; this is the same look)."""
    fig.suptitle(title, fontsize=12, fontweight="bold", y=1 - 0.12 / fig.get_figheight())
    w, h = fig.get_size_inches()
    axes = [a for a in fig.axes if a.get_subplotspec() is not None]
    nrows, ncols = axes[0].get_subplotspec().get_gridspec().get_geometry() if axes else (1, 1)
    top, bottom, left, right = 1 - 0.75 / h, 0.55 / h, 0.8 / w, 1 - 0.2 / w
    row_h = (h * (top - bottom)) / nrows
    col_w = (w * (right - left)) / ncols
    fig.subplots_adjust(top=top, bottom=bottom, left=left, right=right, hspace=0.8 / max(row_h - 0.8, 0.5),
                        wspace=0.85 / max(col_w - 0.85, 0.5))
    return fig


@dataclass(frozen=True)
class FigureSpec:
    """One figure of the report: its key, title, the paper's figure it re-draws, the function drawing it (from a
    Results) and its caption."""

    key: str
    title: str
    paper_ref: str
    draw: Callable
    caption: str


#: The report's figures in page order: each drawing function registers itself with :func:`_figure`.
FIGURES: list[FigureSpec] = []


def _figure(key: str, title: str, paper_ref: str, caption: str) -> Callable[[Callable], Callable]:
    """Register the decorated drawing function as the report figure ``key`` (appended to :data:`FIGURES`)."""

    def register(draw: Callable) -> Callable:
        FIGURES.append(FigureSpec(key, title, paper_ref, draw, caption))
        return draw

    return register


# ---------------------------------------------------------------------------------------------------------------


@_figure("coupling", "Coupling between axes", "Fig. 2.3",
         "One flight per axis: the excited axis' reference and angle, and the other axis' angle.")
def fig_coupling(results) -> Figure:
    """Fig. 2.3: the excited axis' reference and angle, and the other axis' angle, in one flight."""
    fig, ax, _ = _grid(results)
    for j, a, ar in _panels(results, ax, lambda ar: ar if ar.flights else None, ("flights",), what="flights"):
        other = "roll" if a == "pitch" else "pitch"
        e = ar.flights[0]
        off = _off_axis(e)
        k = _thin(e.t.size)
        ax[0, j].plot(e.t[k], e.reference[k] * RAD2DEG, color="0.5", ls="--", lw=1.0, label=f"{a} reference")
        ax[0, j].plot(e.t[k], e.output[k] * RAD2DEG, color="tab:blue", lw=1.0, label=f"{a} angle")
        if off is not None:
            ax[0, j].plot(e.t[k], off[k] * RAD2DEG, color="tab:red", lw=1.0, label=f"{other} angle (not excited)")
        else:
            ax[0, j].text(0.02, 0.04, f"{other} angle not recorded in this flight", transform=ax[0, j].transAxes,
                          fontsize=8, color="0.4")
        ax[0, j].set_xlabel("time (s)")
        ax[0, j].set_ylabel("angle (deg)")
        ratio = (ar.checks or {}).get("coupling") or []
        extra = f", RMS ratio {ratio[0]:.3f}" if ratio else ""
        ax[0, j].set_title(f"{a.capitalize()} excited: effect on {other} ({e.name or 'flight 1'}{extra})")
        ax[0, j].legend(loc="lower right", framealpha=0.9)
    return _finish(fig, "Coupling between the axes (paper Fig. 2.3)")


def _off_axis(e) -> np.ndarray | None:
    """The non-excited axis' angle where the flight record carries it (``meta["other_output"]``, as
    ``sim.simulate_flight`` writes it and ``ident.coupling_ratio`` reads it)."""
    v = e.meta.get("other_output")
    if v is None:
        return None
    v = np.asarray(v, dtype=float)
    return v if v.shape == e.t.shape else None


def _pole_errorbars(axis, table, top: float) -> None:
    """Each 3-pole / 0-zero fit's poles with their +-1 standard deviation (the fit's covariance) as horizontal
    bars stacked above the histogram, one row per flight."""
    rows = [r for r in table.rows if r.get("n_poles") == 3 and r.get("n_zeros") == 0
            and r.get("model") is not None]
    if not rows:
        return
    for k, r in enumerate(rows):
        re = np.real(np.asarray(r["poles"]))
        sd = np.real(np.asarray(r.get("pole_std", np.full(re.size, np.nan))))
        yk = np.full(re.size, top * (1.08 + 0.5 * k / max(len(rows), 1)))
        ok = np.isfinite(sd)
        if np.any(ok):
            axis.errorbar(re[ok], yk[ok], xerr=sd[ok], fmt="o", ms=2.5, color="tab:green", elinewidth=0.8,
                          capsize=1.5, label="pole +- 1 std per fit" if k == 0 else None)


@_figure("poles", "Pole distribution", "Fig. 2.6",
         "Real parts of the poles of every 3-pole / no-zero fit; shaded: the paper's ranges.")
def fig_pole_histograms(results) -> Figure:
    """Fig. 2.6: distribution of the real parts of the poles of every 3-pole / no-zero fit."""
    from quadhinf.report.pipeline import pole_real_parts

    fig, ax, _ = _grid(results)
    for j, a, fits in _panels(results, ax, lambda ar: ar.fits, ("fits",), what="fits"):
        re = pole_real_parts(fits)
        if not re.size:
            _missing(ax[0, j], results, a, ("fits",), what="3-pole fits")
            continue
        lo = min(-12.0, float(np.floor(re.min())))
        bins = np.arange(lo, 0.5, 0.5)
        counts, _, _ = ax[0, j].hist(re, bins=bins, color="tab:blue", edgecolor="white",
                                     label=f"our fits ({re.size} poles)")
        _pole_errorbars(ax[0, j], fits, float(np.max(counts)) if len(counts) else 1.0)
        for k, (b0, b1) in enumerate(((-7, -3), (-10, -8))):
            ax[0, j].axvspan(b0, b1, color="tab:orange", alpha=0.15, label="paper's ranges" if k == 0 else None)
        gp = np.real(ct.poles(paper.nominal_model(a)))
        for k, p in enumerate(gp):
            ax[0, j].axvline(p, color="k", ls=":", lw=1, label="paper's nominal poles" if k == 0 else None)
        ax[0, j].set_xlabel("real part of pole (rad/s)")
        ax[0, j].set_ylabel("count")
        ax[0, j].set_title(f"{a.capitalize()}: poles of 3-pole / 0-zero fits")
        ax[0, j].legend(loc="upper left")
    return _finish(fig, "Distribution of poles (paper Fig. 2.6)")


def _frf_bands(ax_mag, ax_ph, frf, sel) -> None:
    """95 % random-error bands of an FRF estimate (magnitude in dB, phase in deg) where they exist."""
    try:
        lo, hi = frf.magnitude_bounds(0.95)
        plo, phi = frf.phase_bounds(0.95)
    except (ValueError, AttributeError):
        return
    w = np.asarray(frf.omega)[sel]
    with np.errstate(divide="ignore"):
        ax_mag.fill_between(w, 20 * np.log10(np.maximum(lo[sel], 1e-12)), 20 * np.log10(hi[sel]), color="0.6",
                            alpha=0.25, lw=0, label="95 % band (coherence, averages)")
    ax_ph.fill_between(w, plo[sel] * RAD2DEG, phi[sel] * RAD2DEG, color="0.6", alpha=0.25, lw=0)


@_figure("bode", "Bode diagrams of the fits", "Fig. 2.7",
         "Best model of each flight, our nominal, the FRF estimate and the paper's printed nominal model.")
def fig_bode_fits(results) -> Figure:
    """Fig. 2.7: Bode diagrams of the best model of every flight, the nominal, the FRF data with its 95 %
    random-error band and the paper's model; the FRF's coherence below."""
    fig, ax, _ = _grid(results, 3, height=2.6, sharex=True)
    omega = np.logspace(-1, 2.5, 300)
    for j, a, ar in _panels(results, ax, lambda ar: ar if ar.best else None, ("fits",), what="fits"):
        if ar.frfs:
            f = ar.frfs[ar.nominal_index or 0]
            w = np.asarray(f.omega)
            sel = (w >= omega[0]) & (w <= omega[-1])
            h = np.asarray(f.response)[sel]
            _frf_bands(ax[0, j], ax[1, j], f, sel)
            ax[0, j].semilogx(w[sel], 20 * np.log10(np.abs(h)), ".", ms=2.5, color="0.6",
                              label="FRF estimate (nominal's flight)")
            ax[1, j].semilogx(w[sel], np.unwrap(np.angle(h)) * RAD2DEG, ".", ms=2.5, color="0.6")
            ax[2, j].semilogx(w[sel], np.asarray(f.coherence)[sel], "-", color="0.3", lw=1.0)
        for k, G in enumerate(ar.best):
            resp = freqresp(G, omega)
            kw = dict(color="tab:blue", lw=0.8, alpha=0.6,
                      label="best fit per flight (with its delay)" if k == 0 else None)
            ax[0, j].semilogx(omega, 20 * np.log10(np.abs(resp)), **kw)
            ax[1, j].semilogx(omega, np.unwrap(np.angle(resp)) * RAD2DEG, **kw)
        for G, kw in ((ar.nominal, dict(color="tab:red", lw=2.0, label="our nominal")),
                      (paper.nominal_model(a), dict(color="k", lw=1.5, ls="--", label="paper's nominal"))):
            resp = freqresp(G, omega)
            ax[0, j].semilogx(omega, 20 * np.log10(np.abs(resp)), **kw)
            ax[1, j].semilogx(omega, np.unwrap(np.angle(resp)) * RAD2DEG, **kw)
        ax[0, j].set_ylabel("magnitude (dB)")
        ax[1, j].set_ylabel("phase (deg)")
        ax[2, j].set_ylabel("coherence")
        ax[2, j].set_ylim(0, 1.05)
        ax[2, j].set_xlabel("frequency (rad/s)")
        ax[0, j].set_title(f"{a.capitalize()}: reference angle -> angle")
        ax[0, j].legend(loc="lower left")
        ax[0, j].set_ylim(bottom=max(ax[0, j].get_ylim()[0], -60))
    return _finish(fig, "Bode diagrams of the selected transfer functions (paper Fig. 2.7)")


@_figure("fit", "Model against data", "Fig. 2.8",
         "The nominal model driven by the flight's own reference, against the measured angle.")
def fig_fit_vs_data(results) -> Figure:
    """Fig. 2.8: the nominal model's response to a flight's reference (solid) against the measured angle (dashed)."""
    axes = _axes_of(results)
    fig, ax = plt.subplots(2, len(axes), figsize=(_width(len(axes)), 6.4), squeeze=False)
    for j, a, ar in _panels(results, ax, lambda ar: ar if ar.flights and ar.nominal is not None else None,
                            ("flights", "fits"), what="nominal model"):
        picks = [0, len(ar.flights) - 1] if len(ar.flights) > 1 else [0]
        for i, k in enumerate(picks):
            e = ar.flights[k]
            cmp = ident.compare(ar.nominal, e)  # the fit table's own fit percent, over the whole flight
            yhat, fitp = cmp.y_hat, cmp.fit_percent
            win = e.t <= e.t[0] + FIT_WINDOW_S  # a window, so the two curves can be told apart
            th = np.flatnonzero(win)[_thin(int(win.sum()))]
            ax[i, j].plot(e.t[th], e.output[th] * RAD2DEG, "--", color="0.3", lw=1.0, label="measured")
            ax[i, j].plot(e.t[th], np.ravel(yhat)[th] * RAD2DEG, color="tab:red", lw=1.0,
                          label=f"nominal model ({fitp:.1f} % fit)")
            ax[i, j].set_xlabel("time (s)")
            ax[i, j].set_ylabel(f"{a} angle (deg)")
            ax[i, j].set_title(f"{a.capitalize()}, {e.name or f'flight {k + 1}'}: first {FIT_WINDOW_S:g} s "
                               "(fit % over the whole flight)")
            ax[i, j].legend(loc="upper right")
    return _finish(fig, "Nominal model against flight data, same input (paper Fig. 2.8)")


@_figure("uncertainty", "Uncertainty profiles and cover", "Fig. 2.9",
         "Profiles |G_i/G_0 - 1| of every flight's best model, our 2nd-order cover W and the paper's W.")
def fig_uncertainty(results) -> Figure:
    """Fig. 2.9: multiplicative uncertainty profiles |G_i/G0 - 1|, our cover W and the paper's W."""
    fig, ax, _ = _grid(results)
    for j, a, ar in _panels(results, ax, lambda ar: ar if ar.profiles is not None and ar.identified
                            and ar.identified.W is not None else None, ("uncertainty",), what="uncertainty"):
        W = ar.identified.W
        om = ar.omega
        for k, p in enumerate(ar.profiles):
            ax[0, j].semilogx(om, 20 * np.log10(np.maximum(p, 1e-12)), color="0.55", lw=0.8,
                              label="profiles |G_i/G_0 - 1|" if k == 0 else None)
        ax[0, j].semilogx(om, _mag_db(W, om), color="tab:blue", lw=2.0, label="our cover W (2nd order)")
        ax[0, j].semilogx(om, _mag_db(paper.uncertainty_weight(a), om), color="k", ls="--", lw=1.5,
                          label="paper's W")
        ax[0, j].set_xlabel("frequency (rad/s)")
        ax[0, j].set_ylabel("magnitude (dB)")
        ax[0, j].set_title(f"{a.capitalize()}: multiplicative uncertainty")
        ax[0, j].set_ylim(bottom=-60)
        ax[0, j].legend(loc="upper left")
    return _finish(fig, "Multiplicative uncertainty profiles and their cover (paper Fig. 2.9)")


@_figure("weighted", "Singular values and weighted loops", "Figs. 3.2, 3.4",
         "Max singular value of [WsS; WuU; WT] and each channel, on our model and on the paper's model.")
def fig_weighted_loops(results) -> Figure:
    """Figs. 3.2/3.4: closed-loop max singular value and |WsS|, |WuU|, |WT| (rows: identified and printed tracks)."""
    axes = _axes_of(results)
    tracks = ["identified"] + (["printed"] if results.config.printed_track else [])
    fig, ax = plt.subplots(len(tracks), len(axes), figsize=(_width(len(axes)), 3.6 * len(tracks) + 0.6),
                           squeeze=False)
    omega = np.logspace(-2, 4, 500)
    for i, tname in enumerate(tracks):
        for j, a in enumerate(axes):
            tr = getattr(results.axes[a], tname)
            if tr is None or tr.K is None or tr.Ws is None:
                _missing(ax[i, j], results, a, ("weights", "synthesis"), tname, what="H-inf design")
                continue
            lw = loops.weighted(tr.G, tr.K, Ws=tr.Ws, Wu=0.05, W=tr.W)
            mags = {k: loops.magnitude(v, omega) for k, v in lw.items()}
            sigma = np.sqrt(sum(m**2 for m in mags.values()))  # one input: the max singular value is the 2-norm
            ax[i, j].semilogx(omega, 20 * np.log10(sigma), color="tab:blue", lw=2.2, label="max singular value")
            for k, c, ls in (("WsS", "tab:red", "-"), ("WuU", "tab:green", "-"), ("WT", "tab:orange", ":")):
                ax[i, j].semilogx(omega, 20 * np.log10(mags[k]), color=c, ls=ls, lw=1.5,
                                  label=f"|{k}| (peak {mags[k].max():.3g})")
            ax[i, j].axhline(0, color="k", lw=0.8)
            ax[i, j].set_ylim(-80, 10)
            ax[i, j].set_xlabel("frequency (rad/s)")
            ax[i, j].set_ylabel("magnitude (dB)")
            gam = tr.numbers.get("gamma_opt")
            ax[i, j].set_title(f"{a.capitalize()}, {tname} model: a = {tr.a:.3g}, gamma_opt = {gam:.4g}")
            ax[i, j].legend(loc="lower left")
    return _finish(fig, "Closed-loop singular values and WsS, WuU, WT (paper Figs. 3.2, 3.4)")


@_figure("step", "Step responses and control effort", "Figs. 3.3, 3.5",
         "The 1 kHz reduced controller on the nominal model (red) and on uncertain plants (grey).")
def fig_step_uncertain(results) -> Figure:
    """Figs. 3.3/3.5: unit-step response and control effort, nominal (red) and uncertain plants (grey)."""
    fig, ax, _ = _grid(results, 2, height=3.3)
    for j, a, tr in _panels(results, ax, lambda ar: ar.identified if ar.identified
                            and ar.identified.loops.get("hinf_1khz") is not None else None,
                            ("synthesis", "reduce", "step"), "identified", what="1 kHz loop"):
        nom = tr.loops["hinf_1khz"]
        for k, trace in enumerate(tr.uncertain):
            lab = f"uncertain plants ({len(tr.uncertain)})" if k == 0 else None
            kw = dict(color="0.6", lw=0.7, alpha=0.8, label=lab)
            ax[0, j].plot(trace["t"], trace["y"], **kw)
            ax[1, j].plot(trace["t"], trace["u"], **kw)
        if not tr.uncertain:
            ax[0, j].text(0.5, 0.3, "uncertain plants not available (sim.monte_carlo)", transform=ax[0, j].transAxes,
                          ha="center", fontsize=8, color="0.4")
        ax[0, j].plot(nom["t"], nom["y"], color="tab:red", lw=1.8, label="nominal")
        ax[1, j].plot(nom["t"], nom["u"], color="tab:red", lw=1.8, label="nominal")
        ax[0, j].axhline(1.0, color="k", lw=0.6, ls="--")
        m = nom["metrics"]
        ax[0, j].set_title(f"{a.capitalize()}: step response (overshoot {m.get('overshoot', np.nan):.2g} %, "
                           f"settling {m.get('settling_time', np.nan):.3g} s)")
        ax[1, j].set_title(f"{a.capitalize()}: control effort")
        ax[0, j].set_ylabel("angle (rad), unit-step reference")
        ax[1, j].set_ylabel("command u (rad)")
        for i in range(2):
            ax[i, j].set_xlabel("time (s)")
            ax[i, j].legend(loc="lower right" if i == 0 else "upper right")
    return _finish(fig, "Nominal and uncertain closed loops, 1 kHz H-inf controller (paper Figs. 3.3, 3.5)")


@_figure("disturbance", "Comparison under disturbance and noise", "Fig. 4.2",
         "One uncertain plant (the same Delta for all three controllers), output disturbance step 0.1 at "
         "t = 1 s, uniform sensor noise up to 0.02 on the measurement the controller sees; the curves are the "
         "true angle. Overshoot is measured before the disturbance.")
def fig_disturbance(results) -> Figure:
    """Fig. 4.2: H-inf, PID and mu on one uncertain plant with a step disturbance (0.1) and sensor noise (0.02)."""
    fig, ax, _ = _grid(results, height=3.8)
    for j, a, tr in _panels(results, ax, lambda ar: _filled(ar.identified, "disturbance"),
                            ("synthesis", "reduce", "disturbance"), "identified", what="simulation"):
        first = None
        for name, trace in tr.disturbance.items():
            first = first or trace
            ov = tr.numbers.get(f"dist_{name}_overshoot", np.nan)
            ax[0, j].plot(trace["t"], trace["y"], color=COLORS.get(name), lw=1.1,
                          label=f"{LABELS_1KHZ.get(name, name)} (overshoot {ov:.2g} %)")
        ax[0, j].plot(first["t"], first.get("r", np.ones_like(first["t"])), color="k", ls="--", lw=0.8,
                      label="reference")
        ax[0, j].set_xlabel("time (s)")
        ax[0, j].set_ylabel("angle (rad)")
        ax[0, j].set_title(f"{a.capitalize()}: step, disturbance 0.1, noise up to 0.02")
        ax[0, j].legend(loc="lower right")
    return _finish(fig, "H-inf, PID and mu-synthesis under disturbance and sensor noise (paper Fig. 4.2)")


def _fig_mu(results, key: str, title: str, what: str) -> Figure:
    fig, ax, _ = _grid(results)
    for j, a, tr in _panels(results, ax, lambda ar: _filled(ar.identified, "mu_curves"), ("synthesis", "mu"),
                            "identified", what="mu analysis"):
        for name, c in tr.mu_curves.items():
            ax[0, j].semilogx(c["omega"], c[key], color=COLORS.get(name), lw=1.6,
                              label=f"{LABELS.get(name, name)} (peak {np.max(c[key]):.3g})")
        ax[0, j].axhline(1.0, color="k", lw=0.8, ls="--")
        ax[0, j].set_xlabel("frequency (rad/s)")
        ax[0, j].set_ylabel("mu (upper bound)")
        ax[0, j].set_title(f"{a.capitalize()}: {what}")
        ax[0, j].legend(loc="best")
    return _finish(fig, title)


@_figure("mu_rs", "Robust stability", "Fig. 4.3",
         "mu for the uncertainty block alone (equals |W T| for this one-block problem); < 1: robustly stable.")
def fig_mu_rs(results) -> Figure:
    """Fig. 4.3: robust-stability mu of the H-inf, PID and mu controllers."""
    return _fig_mu(results, "rs", "Robust stability, structured singular value (paper Fig. 4.3)", "robust stability")


@_figure("mu_rp", "Robust performance", "Fig. 4.4",
         "mu for the uncertainty and performance blocks; < 1: robust performance.")
def fig_mu_rp(results) -> Figure:
    """Fig. 4.4: robust-performance mu of the H-inf, PID and mu controllers."""
    return _fig_mu(results, "rp", "Robust performance, structured singular value (paper Fig. 4.4)",
                   "robust performance")


@_figure("monte_carlo", "Monte-Carlo distributions", "(beyond the paper)",
         "Overshoot and 2 % settling time over uncertain plants G (1 + W Delta), each controller at 1 kHz; "
         "both are measured before the output disturbance at t = 1 s (runs not settled by then are left "
         "out of the settling histogram and counted in the JSON's settled share).")
def fig_monte_carlo(results) -> Figure:
    """Monte-Carlo distributions of overshoot and settling time over uncertain plants, per controller."""
    fig, ax, _ = _grid(results, 2, height=3.2)
    for j, a, tr in _panels(results, ax, lambda ar: _filled(ar.identified, "mc"),
                            ("synthesis", "reduce", "monte_carlo"), "identified", what="Monte-Carlo"):
        for i, (field, unit, lab) in enumerate((("overshoot", "%", "overshoot"),
                                                ("settling_time", "s", "2 % settling time"))):
            data = {n: np.asarray(getattr(r, field), float)[np.asarray(r.stable, bool)] for n, r in tr.mc.items()}
            data = {n: d[np.isfinite(d)] for n, d in data.items()}
            allv = np.concatenate([d for d in data.values() if d.size]) if any(d.size for d in data.values()) else None
            if allv is None:
                continue
            bins = np.linspace(0, np.percentile(allv, 99.5) * 1.05 + 1e-9, 50)
            for n, d in data.items():
                ax[i, j].hist(np.clip(d, bins[0], bins[-1]), bins=bins, histtype="stepfilled", alpha=0.35,
                              color=COLORS.get(n), edgecolor=COLORS.get(n),
                              label=f"{LABELS_1KHZ.get(n, n)}: median {np.median(d):.3g} {unit}" if d.size else None)
            ax[i, j].set_xlabel(f"{lab} ({unit})")
            ax[i, j].set_ylabel("runs")
            n_runs = next(iter(tr.mc.values())).overshoot.size if tr.mc else 0
            ax[i, j].set_title(f"{a.capitalize()}: {lab}, {n_runs} uncertain plants")
            ax[i, j].legend(loc="upper right")
    return _finish(fig, "Monte-Carlo over uncertain plants, disturbance 0.1 and noise 0.02")


@_figure("nonlinear", "Nonlinear flights", "(beyond the paper)",
         "Step responses of the nonlinear attitude simulator (rotor lag, motor limits, PD inner loop) with "
         "mass, inertia, arm and rotor parameters spread by 10 %, under the 1 kHz H-inf controller.")
def fig_nonlinear(results) -> Figure:
    """The 1 kHz H-inf controller flying the nonlinear simulator with randomised airframes: step responses."""
    fig, ax, _ = _grid(results, height=3.6)
    for j, a, r in _panels(results, ax, lambda ar: _filled(ar.nonlinear, "traces"),
                           ("synthesis", "reduce", "nonlinear"), "identified", what="nonlinear flights"):
        for k, trace in enumerate(r.traces):
            step = float(np.max(np.abs(trace["r"]))) or 1.0
            ax[0, j].plot(trace["t"], trace["y"] / step, color="tab:blue", lw=0.8, alpha=0.6,
                          label=f"flights ({len(r.traces)} of {r.overshoot.size} shown)" if k == 0 else None)
        ax[0, j].axhline(1.0, color="k", lw=0.6, ls="--")
        st = np.asarray(r.stable, bool)
        ov = np.asarray(r.overshoot, float)[st]
        ax[0, j].set_title(f"{a.capitalize()}: {int(st.sum())}/{st.size} stable, median overshoot "
                           f"{np.median(ov) if ov.size else float('nan'):.2g} %")
        ax[0, j].set_xlabel("time (s)")
        ax[0, j].set_ylabel("angle / step size")
        ax[0, j].legend(loc="lower right")
    return _finish(fig, "Nonlinear simulator, randomised airframes, 1 kHz H-inf in cascade with the PD loop")


def render_png(fig: Figure, dpi: int = 100) -> bytes:
    """The figure as PNG bytes; the figure is closed afterwards."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def _render(key: str, results) -> tuple[bytes | Exception, float]:
    """PNG bytes of figure ``key`` (or the exception that stopped it) and the seconds it took."""
    import time

    t0 = time.perf_counter()
    spec = next(s for s in FIGURES if s.key == key)
    try:
        png: bytes | Exception = render_png(spec.draw(results))
    except Exception as exc:  # one broken figure must not lose the report; the page shows the error
        plt.close("all")
        png = exc
    return png, time.perf_counter() - t0


#: The Results a worker process draws from (sent once per report by :func:`draw_all`).
_KEPT: dict = {}


def _keep(results) -> None:
    _KEPT["results"] = results


def _render_kept(key: str) -> tuple[bytes | Exception, float]:
    return _render(key, _KEPT["results"])


def _release() -> None:
    _KEPT.clear()


def draw_all(results, *, progress: Callable[[str], None] | None = None, jobs: int | None = None,
             seconds: dict | None = None) -> dict[str, bytes | Exception]:
    """PNG bytes of every figure in :data:`FIGURES`, or the exception that stopped one (reported, not hidden).

    ``jobs`` processes draw them (default :func:`quadhinf.report.parallel.default_jobs`): the PNGs are the same
    bytes either way. ``seconds``, when given, receives
    each figure's drawing time (s) by key."""
    from quadhinf.report import parallel

    pool = parallel.workers(min(parallel.check_jobs(jobs), len(FIGURES)) - 1)
    sent: list = []
    took_by_key: dict = {}  # not ``seconds`` itself: that may be inside ``results``, which a thread is pickling

    def report(key: str, png, took: float) -> None:
        took_by_key[key] = took
        if progress:
            status = "ok" if isinstance(png, bytes) else f"FAILED: {png}"
            progress(f"figure {key:<32} {status} ({took:.2f} s)")

    def here(key: str):
        png, took = _render(key, results)
        report(key, png, took)
        return png

    def there(worker, key: str):
        if worker not in sent:
            worker.call("quadhinf.report.figures:_keep", results)
            sent.append(worker)
        png, took = worker.call("quadhinf.report.figures:_render_kept", key)
        report(key, png, took)
        return png

    done = parallel.run_queue([s.key for s in FIGURES], here, there, pool)
    for worker in sent:
        try:
            worker.call("quadhinf.report.figures:_release")
        except (parallel.WorkerError, parallel.TaskError):
            pass
    if seconds is not None:
        seconds.update({s.key: took_by_key[s.key] for s in FIGURES if s.key in took_by_key})
    return {s.key: done[s.key] for s in FIGURES}


def fig_identification(experiments: list, models: list, frfs: list | None = None, *, nominal=None) -> Figure:
    """Bode magnitude of each record's FRF with its best model, and the best model against up to three records."""
    n_time = min(3, len(experiments))
    fig, ax = plt.subplots(1 + n_time, 1, figsize=(9.5, 3.0 * (1 + n_time) + 0.5), squeeze=False)
    omega = np.logspace(-1, 2.5, 300)
    for k, G in enumerate(models):
        c = plt.cm.tab10(k % 10)
        if frfs:
            f = frfs[k]
            ax[0, 0].semilogx(f.omega, 20 * np.log10(np.abs(f.response)), ".", ms=2, color=c, alpha=0.5)
        ax[0, 0].semilogx(omega, _mag_db(G, omega), color=c, lw=1.2, label=experiments[k].name or f"record {k + 1}")
    if nominal is not None:
        ax[0, 0].semilogx(omega, _mag_db(nominal, omega), color="k", lw=2.0, ls="--", label="nominal")
    ax[0, 0].set_xlabel("frequency (rad/s)")
    ax[0, 0].set_ylabel("magnitude (dB)")
    ax[0, 0].set_title("Frequency response (dots) and best model per record (lines)")
    ax[0, 0].legend(loc="lower left", ncol=2)
    for i in range(n_time):
        e, G = experiments[i], models[i]
        cmp = ident.compare(G, e)
        yhat, fitp = cmp.y_hat, cmp.fit_percent
        a = ax[1 + i, 0]
        th = _thin(e.t.size)
        a.plot(e.t[th], e.reference[th] * RAD2DEG, color="0.6", lw=0.8, label="reference")
        a.plot(e.t[th], e.output[th] * RAD2DEG, "--", color="0.2", lw=1.0, label="measured")
        a.plot(e.t[th], yhat[th] * RAD2DEG, color="tab:red", lw=1.0, label=f"model ({fitp:.1f} % fit)")
        a.set_xlabel("time (s)")
        a.set_ylabel(f"{e.axis} angle (deg)")
        a.set_title(e.name or f"record {i + 1}")
        a.legend(loc="upper right")
    return _finish(fig, "Identification")
