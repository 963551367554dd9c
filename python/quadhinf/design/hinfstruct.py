"""Fixed-structure H-inf tuning (MATLAB ``hinfstruct`` / ``systune``): PID, PI-D, PDF, angle/rate cascades and
user-defined tunable blocks tuned against the mixed-sensitivity weights of the full-order design, over one plant
or a whole flight campaign at once.

``hinfstruct(plants, structure, Ws=..., Wu=..., W=...)`` minimises the worst case over ``plants`` of the stacked
norm ``||[Ws S; Wu K S; W T]||inf`` subject to closed-loop stability of every plant. The problem is built on
:class:`~quadhinf.design.plant.GeneralizedPlant` (``mixsyn`` augmentation); the block's measurements are taken
from it by a static map: ``e`` is its measurement, ``r`` the exogenous input, ``y = r - e`` the plant output, and
``rate`` the plant's second output (or dy/dt of a strictly proper SISO plant). For two-degree-of-freedom blocks
("pi-d", the cascade) the third channel is therefore W times the reference-to-output map, which equals the
loop's complementary sensitivity only for error feedback; their robust stability is the loop's, checked by
:meth:`StructuredDesign.robust_stability`.

The optimisation (Rust core, ``quadcore::design``): nonsmooth BFGS with a weak-Wolfe line search (HIFOO's first
phase) in log-scaled parameters, the norm on a frequency grid with golden-section refinement of the peaks, its
gradient from the singular vectors at the peak (Apkarian & Noll), every seeded start in parallel. The reported
``norms`` are then certified by the Hamiltonian H-inf norm of each closed loop.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import control as ct
import numpy as np

from quadhinf import _core
from quadhinf._lti import as_ss, is_discrete, matrices
from quadhinf._validate import as_int, as_positive, as_seed
from quadhinf.design.hinfstruct_blocks import (
    TunableSS,
    cascade_block,
    pdf_block,
    pi_d_block,
    pid_block,
)
from quadhinf.design.plant import GeneralizedPlant
from quadhinf.errors import SynthesisError

__all__ = ["CONSTRAINTS", "STRUCTURES", "StructuredDesign", "hinfstruct", "structure_block"]

#: Names accepted as ``structure``.
STRUCTURES = ("pid", "pi-d", "pdf", "cascade")


def structure_block(structure, *, n: float = 100.0, tune_n: bool = False, dt: float | None = None,
                    feedforward: bool = False) -> TunableSS:
    """The tunable block of a structure name (see :data:`STRUCTURES`) or a :class:`TunableSS` itself."""
    if isinstance(structure, TunableSS):
        if dt is not None and structure.dt is None:
            return structure.discretize(dt)
        if dt is not None and abs(structure.dt - dt) > 1e-12 * dt:
            raise ValueError(f"structure has dt={structure.dt} s but dt={dt} s was asked")
        return structure
    if not isinstance(structure, str):
        raise TypeError(f"structure must be one of {STRUCTURES} or a TunableSS, got {type(structure).__name__}")
    key = structure.lower()
    if key == "pid":
        return pid_block(n=n, tune_n=tune_n, dt=dt)
    if key == "pdf":
        return pdf_block(n=n, tune_n=tune_n, dt=dt)
    if key in ("pi-d", "pid-measurement"):
        return pi_d_block(n=n, tune_n=tune_n, dt=dt)
    if key == "cascade":
        return cascade_block(n=n, tune_n=tune_n, dt=dt, feedforward=feedforward)
    raise ValueError(f"structure must be one of {STRUCTURES} or a TunableSS, got {structure!r}")


def _plant_list(plants) -> list:
    if isinstance(plants, (ct.TransferFunction, ct.StateSpace)):
        return [plants]
    if isinstance(plants, (list, tuple)) and plants:
        return list(plants)
    raise TypeError("plants must be a python-control model or a non-empty list of them")


def _split_plant(i: int, G, dt: float | None = None) -> tuple[ct.StateSpace, np.ndarray | None]:
    """(SISO angle model, rate rows [C_rate, D_rate] or None): a model with two outputs gives the rate as its
    second output. A discrete plant is taken as it is when it is sampled at the structure's ``dt``."""
    name = f"plants[{i}]"
    if isinstance(G, ct.StateSpace) and G.noutputs == 2 and G.ninputs == 1:
        A, B, C, D = matrices(as_ss(name, G, siso=False))
        return ct.ss(A, B, C[:1], D[:1]), np.hstack([C[1], D[1]])
    Gs = as_ss(name, G)
    if is_discrete(Gs) and (dt is None or not math.isclose(float(Gs.dt), dt, rel_tol=1e-9)):
        raise ValueError(f"{name} is discrete (dt={Gs.dt}) but the structure is "
                         f"{'continuous' if dt is None else f'sampled at dt={dt}'}: give the continuous model (a "
                         "discrete structure discretises it) or one sampled at the structure's dt")
    return Gs, None


def _sampled(name: str, W, dt: float, method: str):
    """A weight or plant sampled at ``dt`` (a number stays a number)."""
    if isinstance(W, numbers.Real):
        return W
    return ct.sample_system(as_ss(name, W), dt, method=method)


def _generalized(i: int, G, Ws, Wu, W, block: TunableSS) -> GeneralizedPlant:
    """The mixsyn generalized plant of plant i with the measurement rows the block's inputs ask for; for a
    discrete block, sampled at its rate: the plant zero-order held (its input is the held command; the states
    keep their coordinates, so the rate row below holds at the samples) and the weights by Tustin (they weigh
    the continuous signals: a zero-order hold of a weight with poles beyond Nyquist distorts it well below)."""
    Gs, rate_row = _split_plant(i, G, block.dt)
    W = 0.0 if W is None else W
    if block.dt is None:
        Gp = Gs
        P = GeneralizedPlant.mixsyn(Gs, Ws=Ws, Wu=Wu, W=W)
    else:
        dt = block.dt
        Gp = Gs if is_discrete(Gs) else ct.c2d(Gs, dt, method="zoh")
        P = GeneralizedPlant.mixsyn(Gp, Ws=_sampled("Ws", Ws, dt, "tustin"), Wu=_sampled("Wu", Wu, dt, "tustin"),
                                    W=_sampled("W", W, dt, "tustin"))
    Ag, Bg, Cg, Dg = matrices(Gs)
    ng = Ag.shape[0]
    if not np.allclose(P.A[:ng, :ng], matrices(Gp)[0]):
        raise RuntimeError("GeneralizedPlant.mixsyn no longer keeps G's states first")
    n = P.nstates
    Ce, De = P.C2[0], P.D[P.nz]  # e = w - y
    rows_c, rows_d = [], []
    for sig in block.inputs:
        if sig == "e":
            c, d = Ce, De
        elif sig == "r":
            c, d = np.zeros(n), np.array([1.0, 0.0])
        elif sig == "y":
            c, d = -Ce, np.array([1.0, 0.0]) - De
        else:  # rate
            if rate_row is None:
                if is_discrete(Gs):
                    raise ValueError(f"plants[{i}] is discrete: give its rate as the plant's second output")
                if abs(Dg[0, 0]) > 0:
                    raise ValueError(f"plants[{i}] has a feed-through: its rate (dy/dt) is improper; give the "
                                     "rate as the plant's second output")
                rate_row = np.hstack([(Cg @ Ag)[0], (Cg @ Bg)[0]])
            c = np.zeros(n)
            c[:ng] = rate_row[:ng]
            d = np.array([0.0, rate_row[ng]])
        rows_c.append(c)
        rows_d.append(d)
    C = np.vstack([P.C1, np.array(rows_c)])
    D = np.vstack([P.D[: P.nz], np.array(rows_d)])
    return GeneralizedPlant(P.A, P.B, C, D, P.nw, P.nu, P.nz, len(rows_c), P.z_names)


#: Hard loop constraints ``hinfstruct(constraints={...})`` accepts (loop broken at the plant input, L = K G).
CONSTRAINTS = ("max_sensitivity", "max_complementary", "disk_margin", "gain_margin_db", "phase_margin_deg",
               "bandwidth")


def _constraints(constraints) -> tuple:
    """(name, kind, bound, omega_max) rows for the core: kind 0 |S|, 1 |T|, 2 |S - T| (= 2 / disk margin)."""
    if constraints is None:
        return ()
    if not isinstance(constraints, dict):
        raise TypeError(f"constraints must be a dict with keys among {CONSTRAINTS}, got {type(constraints).__name__}")
    out = []
    for name, v in constraints.items():
        if name not in CONSTRAINTS:
            raise ValueError(f"constraints: unknown key {name!r}; use {CONSTRAINTS}")
        v = as_positive(f"constraints[{name!r}]", v)
        if name == "max_sensitivity":
            out.append((name, 0, v, math.inf))
        elif name == "max_complementary":
            out.append((name, 1, v, math.inf))
        elif name == "disk_margin":
            if not v < 2:
                raise ValueError(f"constraints['disk_margin'] must be below 2 (balanced disk), got {v}")
            out.append((name, 2, 2.0 / v, math.inf))
        elif name == "gain_margin_db":
            g = 10 ** (v / 20)
            out.append((name, 2, 2.0 / (2 * (g - 1) / (g + 1)), math.inf))
        elif name == "phase_margin_deg":
            if not v < 180:
                raise ValueError(f"constraints['phase_margin_deg'] must be below 180, got {v}")
            out.append((name, 2, 2.0 / (2 * math.tan(math.radians(v) / 2)), math.inf))
        else:  # bandwidth: |S| <= 1/sqrt(2) up to it
            out.append((name, 0, 1 / math.sqrt(2), v))
    return tuple(out)


@dataclass(frozen=True)
class _ProblemData:
    """Everything the core's problem is built from (plain arrays: picklable for Dask workers)."""

    plants: tuple
    tape: tuple
    names: tuple
    shape: tuple
    lower: tuple
    upper: tuple
    per_decade: int
    constraints: tuple = ()
    penalty: float = 10.0

    def build(self):
        code, a, b, value, ea, eb, ec, ed = self.tape
        return _core.HinfStructProblem(list(self.plants), code, a, b, value, list(self.names), self.shape,
                                       ea, eb, ec, ed, list(self.lower), list(self.upper), self.per_decade,
                                       constraints=[c[1:] for c in self.constraints], penalty=self.penalty)


def _solve_chunk(data: _ProblemData, x0: list, starts: list, seed: int, spread: float, max_iter: int) -> list:
    return data.build().solve(x0, starts, seed=seed, spread=spread, max_iter=max_iter)


@dataclass(frozen=True, repr=False)
class StructuredDesign:
    """A fixed-structure H-inf design.

    ``gains`` the tuned parameters by name; ``controller`` the block at those gains (python-control; SISO error
    feedback u = K (r - y) for blocks on ``e``, else inputs ``inputs``); ``norm`` the worst certified stacked norm
    over the plants and ``norms`` each plant's, with ``peak_frequencies`` (rad/s); ``objective`` the optimiser's
    value (grid with refined peaks, plus the constraint penalty); ``iterations`` of the winning start; ``starts``
    every start's outcome; ``constraints`` each hard constraint's worst ratio over the plants (peak / bound,
    <= 1 when met; disk, gain and phase margins are disk-based, so conservative against the classical ones).
    """

    gains: dict
    controller: ct.StateSpace
    norm: float
    norms: np.ndarray
    peak_frequencies: np.ndarray
    objective: float
    iterations: int
    starts: tuple
    structure: TunableSS
    plants: tuple
    generalized: tuple
    Ws: object
    Wu: object
    W: object
    constraints: dict = field(default_factory=dict)
    notes: tuple = field(default=())

    @property
    def inputs(self) -> tuple[str, ...]:
        return self.structure.inputs

    @property
    def error_feedback(self) -> bool:
        return self.structure.inputs == ("e",)

    def _siso(self) -> ct.StateSpace:
        if not self.error_feedback:
            raise ValueError(f"the structure measures {list(self.inputs)}: this check needs an error-feedback "
                             "controller u = K (r - y)")
        return self.controller

    def closed_loop(self, i: int = 0) -> ct.StateSpace:
        """Plant i's weighted closed loop w -> z = [Ws e; Wu u; W y] (continuous structures)."""
        if self.structure.dt is not None:
            raise ValueError("closed_loop is built in continuous time; the structure is discrete")
        return self.generalized[i].lft(self.controller)

    def peaks(self, i: int = 0) -> dict:
        """H-inf norms of the three weighted channels of plant i and of the stack ("total")."""
        from quadhinf.analysis.norms import hinfnorm

        T = self.closed_loop(i)
        out = {name: hinfnorm(T[k, 0]) for k, name in enumerate(("WsS", "WuU", "WT"))}
        out["total"] = hinfnorm(T)
        return out

    def step(self, i: int = 0, horizon: float = 2.0, dt: float = 1e-3):
        """Unit reference step of plant i's loop: (t, y, u), t in s (continuous structures)."""
        if self.structure.dt is not None:
            raise ValueError("step is simulated in continuous time; the structure is discrete")
        P = self.generalized[i]
        # r -> [y; u]: the same generalized plant with z = [y; u] (y = r - e)
        n = P.nstates
        Cz = np.vstack([-P.C[P.nz], np.zeros(n)])
        Dz = np.vstack([np.array([1.0, 0.0]) - P.D[P.nz], [0.0, 1.0]])
        Pyu = GeneralizedPlant(P.A, P.B, np.vstack([Cz, P.C2]), np.vstack([Dz, P.D[P.nz:]]), 1, 1, 2, P.ny)
        T = Pyu.lft(self.controller)
        t = np.arange(0.0, horizon + dt / 2, dt)
        out = ct.forced_response(T, t, np.ones_like(t)).outputs
        return t, np.asarray(out[0]).ravel(), np.asarray(out[1]).ravel()

    def step_metrics(self, i: int = 0, horizon: float = 2.0) -> dict:
        """``analysis.step_metrics`` of plant i's unit reference step."""
        from quadhinf.analysis.step import step_metrics

        t, y, _ = self.step(i, horizon)
        return step_metrics(t, y)

    def mu(self, i: int = 0, *, omega=None) -> dict:
        """``analysis.mu`` of the loop around plant i with the design's W, Ws, Wu (error-feedback structures)."""
        from quadhinf.analysis.mu import mu

        if self.W is None:
            raise ValueError("mu needs the uncertainty weight W; the design was tuned without one")
        return mu(self.plants[i], self.W, self._siso(), Ws=self.Ws, Wu=self.Wu, omega=omega)

    def robust_stability(self, i: int = 0, *, omega=None) -> float:
        """Peak of |W T| with T the feedback loop's complementary sensitivity (loop broken at the plant input),
        for any structure: <= 1 means robustly stable against the cover."""
        if self.W is None:
            raise ValueError("robust_stability needs the uncertainty weight W")
        P = self.generalized[i]
        w = np.logspace(-3, 5, 4000) if omega is None else np.asarray(omega, float)
        pts = 1j * w if self.structure.dt is None else np.exp(1j * w * self.structure.dt)
        p22 = np.asarray(P.ss(pts))[P.nz:, P.nw]  # (ny, nfreq)
        k = np.asarray(self.controller(pts)).reshape(P.ny, -1)
        L = -np.sum(k * p22, axis=0)
        from quadhinf._lti import freqresp

        Wr = freqresp(as_ss("W", self.W), w)
        out = np.max(np.abs(Wr * L / (1.0 + L)))
        return float(out)

    def monte_carlo(self, i: int = 0, *, n: int = 1000, dt: float = 1e-3, **kwargs):
        """``sim.monte_carlo`` of the loop around plant i (error-feedback structures, discretised at ``dt``
        by Tustin when continuous)."""
        from quadhinf.design.discretize import discretize
        from quadhinf.sim.monte_carlo import monte_carlo

        if self.W is None:
            raise ValueError("monte_carlo needs the uncertainty weight W")
        K = self._siso()
        Kd = K if is_discrete(K) else discretize(K, dt=dt)
        return monte_carlo(self.plants[i], self.W, Kd, n=n, dt=float(Kd.dt), **kwargs)

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={v:.5g}" for k, v in self.gains.items())
        per = "" if len(self.norms) == 1 else f", over {len(self.norms)} plants (min {np.min(self.norms):.4g})"
        return f"StructuredDesign({self.structure.name or 'block'}: {g}; norm={self.norm:.5g}{per})"


def hinfstruct(plants, structure="pid", *, Ws, Wu, W=None, x0=None, n_starts: int = 8, seed: int = 0,
               spread: float = 1.0, max_iter: int = 200, per_decade: int = 40, n: float = 100.0,
               tune_n: bool = False, dt: float | None = None, feedforward: bool = False,
               constraints: dict | None = None, penalty: float = 10.0, client=None) -> StructuredDesign:
    """Tune a fixed-structure controller minimising the worst stacked mixed-sensitivity norm over ``plants``.

    Parameters
    ----------
    plants : a continuous python-control model (reference angle -> angle) or a non-empty list of them (e.g.
        every flight's model). For structures measuring ``"rate"`` a plant may be a 1-input 2-output StateSpace
        [angle; rate]; a SISO strictly proper plant's rate is its output's derivative. With a discrete
        structure a plant may also be discrete at its ``dt`` (used as it is, e.g. an inner loop already closed).
    structure : ``"pid"`` (kp + ki/s + kd n s/(s+n), ``design.pid``'s form), ``"pi-d"`` (derivative on the
        measurement), ``"pdf"`` (kp + kd n s/(s+n)), ``"cascade"`` (angle P around a rate PID with the D-term
        low-pass at ``n``, plus a rate feed-forward with ``feedforward=True``), or a :class:`TunableSS`.
    Ws, Wu, W : the performance, control and (optional) multiplicative-uncertainty weights of ``mixsyn``;
        with ``W`` the robust-stability term W T is part of the stack.
    x0 : starting gains (dict by name or sequence in the block's order); default the block's initial values
        (the first start). It must stabilise every plant (ValueError otherwise).
    n_starts : number of starts: x0 and ``n_starts - 1`` seeded perturbations of it by a factor exp(spread N(0, 1))
        on each (positive) gain; the best result wins. Deterministic per ``seed``, locally or on ``client``.
    max_iter : BFGS iterations per start. per_decade : grid points per decade of the norm's frequency grid.
    n : derivative-filter corner (rad/s) of the built-in structures, tuned too when ``tune_n``.
    dt : sample time (s) of a discrete structure (Tustin); the plants are then ZOH-discretised.
    constraints : hard constraints on every plant's loop (broken at the plant input): ``max_sensitivity`` (peak
        |S|), ``max_complementary`` (peak |T|; limits overshoot), ``disk_margin`` (balanced disk margin alpha),
        ``gain_margin_db`` and ``phase_margin_deg`` (as disk margins), ``bandwidth`` (rad/s: |S| <= 1/sqrt 2
        below it). Enforced by an exact penalty ``penalty * violation`` added to the norm.
    client : a ``dask.distributed.Client``: the starts run as tasks on it (the same result as locally).

    Returns
    -------
    StructuredDesign
    """
    block = structure_block(structure, n=n, tune_n=tune_n, dt=dt, feedforward=feedforward)
    dt = block.dt
    n_starts = as_int("n_starts", n_starts, minimum=1)
    seed = as_seed(seed)
    max_iter = as_int("max_iter", max_iter, minimum=1)
    per_decade = as_int("per_decade", per_decade, minimum=4)
    if isinstance(spread, bool) or not isinstance(spread, numbers.Real) or not (0 <= spread < 10):
        raise ValueError(f"spread must be in [0, 10), got {spread!r}")
    models = _plant_list(plants)
    gps = tuple(_generalized(i, G, Ws, Wu, W, block) for i, G in enumerate(models))
    core_plants = []
    for P in gps:
        A, B, C, D = P.A, P.B, P.C, P.D
        core_plants.append((np.ascontiguousarray(A), np.ascontiguousarray(B), np.ascontiguousarray(C),
                            np.ascontiguousarray(D), P.nw, P.ny, dt))
    tp = block.tape()
    cons = _constraints(constraints)
    penalty = as_positive("penalty", penalty)
    data = _ProblemData(tuple(core_plants), (tp.code, tp.a, tp.b, tp.value, *tp.entries), block.names,
                        (block.nk, block.ny, 1), tuple(block.lower), tuple(block.upper), per_decade, cons, penalty)
    problem = data.build()
    start = block.init if x0 is None else block.as_vector(x0)
    if x0 is None:
        start = _stabilising_start(problem, block, start, seed)
    starts = list(range(n_starts))
    if client is None:
        results = problem.solve(list(start), starts, seed=seed, spread=float(spread), max_iter=max_iter)
    else:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        chunks = [starts[k::workers] for k in range(workers) if starts[k::workers]]
        futures = [client.submit(_solve_chunk, data, list(start), c, seed, float(spread), max_iter, pure=False)
                   for c in chunks]
        results = sorted((r for part in client.gather(futures) for r in part), key=lambda r: r["index"])
    finite = [r for r in results if math.isfinite(r["f"])]
    if not finite:
        raise SynthesisError("no start stabilised every plant; give a stabilising x0")
    best = min(finite, key=lambda r: (r["f"], r["index"]))
    theta = np.asarray(best["theta"])
    K = block.value(theta)
    norms, peaks = _certify(gps, K, dt, problem, theta)
    ratios = np.asarray(problem.evaluate(list(theta))["constraints"], float).reshape(len(gps), len(cons))
    achieved = {c[0]: float(np.max(ratios[:, k])) for k, c in enumerate(cons)}
    notes = tuple(f"constraint {k} not met: peak/bound = {v:.4g} > 1" for k, v in achieved.items() if v > 1 + 1e-3)
    if notes:
        import warnings

        warnings.warn("; ".join(notes) + " (raise penalty or relax it)", RuntimeWarning, stacklevel=2)
    return StructuredDesign(
        gains=dict(zip(block.names, map(float, theta), strict=True)), controller=K, norm=float(np.max(norms)),
        norms=norms, peak_frequencies=peaks, objective=float(best["f"]), iterations=int(best["iterations"]),
        starts=tuple(results), structure=block, plants=tuple(models), generalized=gps, Ws=Ws, Wu=Wu, W=W,
        constraints=achieved, notes=notes,
    )


def _stabilising_start(problem, block: TunableSS, start: np.ndarray, seed: int) -> np.ndarray:
    """The block's initial values when they stabilise every plant, else the first of a seeded log-scale scan
    (gains scaled together over 1e-3..1e3, then random draws) that does."""
    ev = problem.evaluate(list(start))
    if all(ev["stable"]):
        return start
    lo, hi = block.lower, block.upper
    candidates = [start * s for s in np.logspace(-3, 3, 25)]
    rng = np.random.default_rng(seed)
    candidates += [start * np.exp(rng.normal(0.0, 2.0, start.size)) for _ in range(200)]
    for c in candidates:
        if np.all(c > lo) and np.all(c < hi) and all(problem.evaluate(list(c))["stable"]):
            return c
    raise SynthesisError("no stabilising start found around the structure's initial gains; give x0")


def _certify(gps, K, dt, problem, theta) -> tuple[np.ndarray, np.ndarray]:
    """Each plant's stacked norm by the Hamiltonian H-inf norm of its closed loop (continuous), or the core's
    refined grid peak (discrete), with the peak frequencies."""
    from quadhinf.analysis.norms import hinfnorm

    ev = problem.evaluate(list(theta))
    if dt is not None:
        return np.asarray(ev["norm"], float), np.asarray(ev["omega"], float)
    norms, peaks = [], []
    for P, g, w in zip(gps, ev["norm"], ev["omega"], strict=True):
        val, wpk = hinfnorm(P.lft(K), return_frequency=True)
        # the grid optimum is a lower bound of the true peak: keep the certified value
        norms.append(max(val, g))
        peaks.append(wpk if val >= g else w)
    return np.asarray(norms), np.asarray(peaks)
