"""Tunable controller blocks for :func:`quadhinf.design.hinfstruct`: parameters, expressions of them, and a
state-space model whose entries are such expressions (MATLAB's ``realp`` / ``tunableSS`` / ``genss``).

A :class:`Param` is a named real number with bounds and an initial value; arithmetic on parameters (``+ - * /``,
``**`` with an integer, :func:`exp`, :func:`tan`, :func:`sqrt`) builds an :class:`Expr`. A :class:`TunableSS`
takes matrices whose entries are numbers or expressions and inputs named after the signals it measures:

- ``"e"``: the tracking error r - y (the paper's error feedback),
- ``"r"``: the reference, ``"y"``: the measured output (two degrees of freedom, e.g. derivative on measurement),
- ``"rate"``: the plant's second output (the body rate of a cascade; the plant must provide it).

The block is compiled once into a tape the Rust core evaluates with exact forward-mode derivatives. The
built-in structures (:func:`pid_block`, :func:`pdf_block`, :func:`pi_d_block`, :func:`cascade_block`) are
TunableSS built this way, continuous or discrete (Tustin) at a given sample time; user blocks are the same type.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import numpy as np

from quadhinf._validate import as_real

__all__ = [
    "INPUTS", "Expr", "Param", "TunableSS", "cascade_block", "exp", "pdf_block", "pi_d_block", "pid_block",
    "realp", "sqrt", "tan",
]

#: The signals a tunable block may measure (see the module docstring).
INPUTS = ("e", "r", "y", "rate")

_CODES = {"const": 0, "param": 1, "add": 2, "sub": 3, "mul": 4, "div": 5, "neg": 6, "exp": 7, "tan": 8, "sqrt": 9}


class Expr:
    """An expression of parameters (a node of the graph the core differentiates)."""

    __slots__ = ("op", "args", "value")

    def __init__(self, op: str, args: tuple = (), value: float = 0.0):
        self.op, self.args, self.value = op, args, value

    @staticmethod
    def wrap(v) -> Expr:
        if isinstance(v, Expr):
            return v
        x = as_real("expression operand", v)
        if not math.isfinite(x):
            raise ValueError(f"expression constants must be finite, got {x}")
        return Expr("const", (), x)

    def _binary(op: str):
        """The forward and reflected operator methods that build an ``op`` node (the reflected one with the
        operands swapped, so ``2 - x`` is ``sub(2, x)``)."""

        def forward(self, o):
            return Expr(op, (self, Expr.wrap(o)))

        def reflected(self, o):
            return Expr(op, (Expr.wrap(o), self))

        return forward, reflected

    __add__, __radd__ = _binary("add")
    __sub__, __rsub__ = _binary("sub")
    __mul__, __rmul__ = _binary("mul")
    __truediv__, __rtruediv__ = _binary("div")
    del _binary

    def __neg__(self):
        return Expr("neg", (self,))

    def __pos__(self):
        return self

    def __pow__(self, k):
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 0:
            raise ValueError(f"only non-negative integer powers of expressions are supported, got {k!r}")
        out = Expr.wrap(1.0)
        for _ in range(int(k)):
            out = out * self
        return out

    def evaluate(self, theta: dict) -> float:
        """The value at the parameter values ``theta`` (dict name -> value), in Python (for checks)."""
        if self.op == "const":
            return self.value
        if self.op == "param":
            return float(theta[self.name])  # type: ignore[attr-defined]
        a = [x.evaluate(theta) for x in self.args]
        return {
            "add": lambda: a[0] + a[1], "sub": lambda: a[0] - a[1], "mul": lambda: a[0] * a[1],
            "div": lambda: a[0] / a[1], "neg": lambda: -a[0], "exp": lambda: math.exp(a[0]),
            "tan": lambda: math.tan(a[0]), "sqrt": lambda: math.sqrt(a[0]),
        }[self.op]()

    def params(self) -> list[Param]:
        out: list[Param] = []
        seen: set[int] = set()
        stack = [self]
        while stack:
            e = stack.pop()
            if id(e) in seen:
                continue
            seen.add(id(e))
            if isinstance(e, Param):
                out.append(e)
            stack.extend(e.args)
        return out

    def __repr__(self) -> str:
        if self.op == "const":
            return repr(self.value)
        return f"{self.op}({', '.join(map(repr, self.args))})"


class Param(Expr):
    """A tunable real parameter: ``name``, initial value ``init``, bounds ``lower < init < upper``."""

    __slots__ = ("name", "init", "lower", "upper")

    def __init__(self, name: str, init: float, *, lower: float = -math.inf, upper: float = math.inf):
        super().__init__("param")
        if not isinstance(name, str) or not name:
            raise TypeError(f"a parameter needs a non-empty str name, got {name!r}")
        self.name = name
        self.init = as_real(f"{name} init", init)
        self.lower = as_real(f"{name} lower", lower)
        self.upper = as_real(f"{name} upper", upper)
        if math.isnan(self.lower) or math.isnan(self.upper) or not self.lower < self.upper:
            raise ValueError(f"bounds of {name}: lower {self.lower} must be below upper {self.upper} (the bounds "
                             "leave no value to tune)")
        if not (math.isfinite(self.init) and self.lower < self.init < self.upper):
            raise ValueError(f"{name}: init {self.init} must be finite and strictly inside its bounds "
                             f"({self.lower}, {self.upper})")

    def __repr__(self) -> str:
        return f"Param({self.name!r}, {self.init:g}, lower={self.lower:g}, upper={self.upper:g})"


def realp(name: str, init: float, *, lower: float = -math.inf, upper: float = math.inf) -> Param:
    """A tunable parameter (MATLAB ``realp``): ``name``, initial value, open bounds ``(lower, upper)``."""
    return Param(name, init, lower=lower, upper=upper)


def exp(x) -> Expr:
    return Expr("exp", (Expr.wrap(x),))


def tan(x) -> Expr:
    return Expr("tan", (Expr.wrap(x),))


def sqrt(x) -> Expr:
    return Expr("sqrt", (Expr.wrap(x),))


def _matrix(name: str, m, shape: tuple[int, int] | None) -> list[list]:
    if isinstance(m, np.ndarray):
        m = m.tolist()
    if isinstance(m, (Expr, numbers.Real)):
        m = [[m]]
    if not isinstance(m, Sequence) or (len(m) and not all(isinstance(r, (Sequence, np.ndarray)) for r in m)):
        raise TypeError(f"{name} must be a 2-D list of numbers or expressions")
    rows = [list(r) for r in m]
    if rows and len({len(r) for r in rows}) != 1:
        raise ValueError(f"{name}: rows of unequal length")
    if shape is not None:
        r, c = shape
        if (len(rows), len(rows[0]) if rows else c) != (r, c) and not (r * c == 0 and not rows):
            raise ValueError(f"{name} must be {r}x{c}, got {len(rows)}x{len(rows[0]) if rows else 0}")
    for row in rows:
        for v in row:
            if not isinstance(v, Expr):
                x = as_real(f"{name} entry", v)
                if not math.isfinite(x):
                    raise ValueError(f"{name} has a non-finite entry {x}")
    return rows


@dataclass(frozen=True)
class _Tape:
    code: np.ndarray
    a: np.ndarray
    b: np.ndarray
    value: np.ndarray
    entries: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class TunableSS:
    """A state-space block x' = A x + B y, u = C x + D y whose entries are numbers or expressions of
    :class:`Param` (``dt`` > 0: discrete, x[k+1] = A x[k] + B y[k], at that sample time in s).

    ``inputs`` names the measured signals (a subset of :data:`INPUTS`, in order); the block has one output, the
    plant input. ``A`` is nk x nk, ``B`` nk x len(inputs), ``C`` 1 x nk, ``D`` 1 x len(inputs).
    """

    def __init__(self, A, B, C, D, *, inputs: Sequence[str] = ("e",), dt: float | None = None, name: str = ""):
        inputs = tuple(inputs)
        if not inputs or any(i not in INPUTS for i in inputs) or len(set(inputs)) != len(inputs):
            raise ValueError(f"inputs must be distinct names among {INPUTS}, got {inputs!r}")
        if "e" in inputs and ("r" in inputs or "y" in inputs):
            raise ValueError("inputs: 'e' is r - y; give either 'e' or 'r'/'y'")
        ny = len(inputs)
        Dm = _matrix("D", D, (1, ny))
        Cm = _matrix("C", C, None)
        nk = len(Cm[0]) if Cm else 0
        self.A = _matrix("A", A, (nk, nk)) if nk else []
        self.B = _matrix("B", B, (nk, ny)) if nk else []
        self.C = Cm if nk else [[]]
        self.D = Dm
        self.inputs = inputs
        self.nk, self.ny = nk, ny
        if dt is not None:
            dt = as_real("dt", dt)
            if not (dt > 0 and math.isfinite(dt)):
                raise ValueError(f"dt must be a positive sample time (s) or None, got {dt}")
        self.dt = dt
        self.name = name
        found: dict[str, Param] = {}
        for m in (self.A, self.B, self.C, self.D):
            for row in m:
                for v in row:
                    if isinstance(v, Expr):
                        for p in v.params():
                            if p.name in found and found[p.name] is not p:
                                raise ValueError(f"two different parameters are named {p.name!r}")
                            found[p.name] = p
        if not found:
            raise ValueError("the block has no tunable parameter")
        self.params: tuple[Param, ...] = tuple(sorted(found.values(), key=lambda p: p.name))

    # -- parameters --------------------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    @property
    def init(self) -> np.ndarray:
        return np.array([p.init for p in self.params])

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.params])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.params])

    def as_vector(self, values) -> np.ndarray:
        """Parameter values in the block's order from a dict (name -> value) or a sequence; missing names of a
        dict keep their initial value."""
        if isinstance(values, dict):
            unknown = set(values) - set(self.names)
            if unknown:
                raise ValueError(f"x0: unknown parameter(s) {sorted(unknown)}; the block has {list(self.names)}")
            return np.array([as_real(f"x0[{p.name!r}]", values.get(p.name, p.init)) for p in self.params])
        v = np.asarray(values, dtype=float).ravel()
        if v.size != len(self.params):
            raise ValueError(f"x0 needs {len(self.params)} values ({list(self.names)}), got {v.size}")
        return v

    # -- evaluation --------------------------------------------------------------------------------------
    def matrices(self, theta) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) as float arrays at the parameter values ``theta`` (dict or sequence)."""
        vals = dict(zip(self.names, self.as_vector(theta), strict=True))

        def ev(m, r, c):
            out = np.zeros((r, c))
            for i, row in enumerate(m):
                for j, v in enumerate(row):
                    out[i, j] = v.evaluate(vals) if isinstance(v, Expr) else float(v)
            return out

        nk, ny = self.nk, self.ny
        return ev(self.A, nk, nk), ev(self.B, nk, ny), ev(self.C, 1, nk), ev(self.D, 1, ny)

    def value(self, theta) -> ct.StateSpace:
        """The block at ``theta`` as a python-control StateSpace (inputs ``self.inputs``, one output)."""
        A, B, C, D = self.matrices(theta)
        kw = {"dt": self.dt} if self.dt else {}
        return ct.ss(A, B, C, D, **kw) if self.nk else ct.ss([], [], [], D, **kw)

    def tape(self) -> _Tape:
        """The expression graph in topological order as the core's arrays (code, a, b, value) and the entry
        arrays of A, B, C, D (tape node or -1 for zero)."""
        index: dict[int, int] = {}
        alive: list[Expr] = []  # keeps wrapped constants alive so their ids stay unique while indexed
        code: list[int] = []
        aa: list[int] = []
        bb: list[int] = []
        value: list[float] = []
        pidx = {p.name: i for i, p in enumerate(self.params)}

        def emit(e: Expr) -> int:
            stack = [(e, False)]
            while stack:
                node, ready = stack.pop()
                if id(node) in index:
                    continue
                if not ready:
                    stack.append((node, True))
                    stack.extend((a, False) for a in node.args if id(a) not in index)
                    continue
                args = [index[id(a)] for a in node.args]
                code.append(_CODES[node.op])
                aa.append(pidx[node.name] if isinstance(node, Param) else (args[0] if args else 0))
                bb.append(args[1] if len(args) > 1 else 0)
                value.append(node.value if node.op == "const" else 0.0)
                index[id(node)] = len(code) - 1
                alive.append(node)
            return index[id(e)]

        def entries(m) -> np.ndarray:
            out = []
            for row in m:
                for v in row:
                    if isinstance(v, Expr):
                        out.append(emit(v))
                    elif float(v) == 0.0:
                        out.append(-1)
                    else:
                        out.append(emit(Expr.wrap(v)))
            return np.array(out, dtype=np.int64)

        ents = (entries(self.A), entries(self.B), entries(self.C), entries(self.D))
        return _Tape(np.array(code, dtype=np.int64), np.array(aa, dtype=np.int64), np.array(bb, dtype=np.int64),
                     np.array(value, dtype=float), ents)

    def discretize(self, dt: float) -> TunableSS:
        """Tustin discretisation at ``dt`` (s), expression-wise. Needs a diagonal A (as the built-in structures
        have); give other blocks in discrete form directly."""
        if self.dt is not None:
            raise ValueError("the block is already discrete")
        dt = as_real("dt", dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive sample time (s), got {dt}")
        nk = self.nk
        for i in range(nk):
            for j in range(nk):
                if i != j and (isinstance(self.A[i][j], Expr) or float(self.A[i][j]) != 0.0):
                    raise ValueError("discretize: A must be diagonal; give the block in discrete form instead")
        # Tustin with M = (I - A dt/2)^-1 diagonal: Ad = M (I + A dt/2), Bd = M B dt, Cd = C M, Dd = D + C M B dt/2
        m = [1.0 / (1.0 - self.A[i][i] * (dt / 2)) for i in range(nk)]
        Ad = [[(m[i] * (1.0 + self.A[i][i] * (dt / 2)) if i == j else 0.0) for j in range(nk)] for i in range(nk)]
        Bd = [[m[i] * self.B[i][j] * dt for j in range(self.ny)] for i in range(nk)]
        Cd = [[self.C[0][i] * m[i] for i in range(nk)]]
        Dd = [[self.D[0][j] + sum((self.C[0][i] * m[i] * self.B[i][j] * (dt / 2) for i in range(nk)), 0.0)
               for j in range(self.ny)]]
        return TunableSS(Ad, Bd, Cd, Dd, inputs=self.inputs, dt=dt, name=self.name)

    def __repr__(self) -> str:
        kind = f"dt={self.dt:g}" if self.dt else "continuous"
        return (f"TunableSS({self.name or 'block'}: {self.nk} states, inputs {list(self.inputs)}, {kind}, "
                f"params {list(self.names)})")


# ----------------------------------------------------------------------------------------------------------
# built-in structures


def _gain(name: str, init: float, lower: float = 0.0) -> Param:
    return Param(name, init, lower=lower)


def _filter(n, tune_n: bool):
    n = as_real("n", n)
    if not (n > 0 and math.isfinite(n)):
        raise ValueError(f"n (derivative filter, rad/s) must be positive, got {n}")
    return Param("n", n, lower=0.0) if tune_n else n


def _maybe_discrete(block: TunableSS, dt: float | None) -> TunableSS:
    return block if dt is None else block.discretize(dt)


def pid_block(*, n: float = 100.0, tune_n: bool = False, dt: float | None = None,
              init: tuple[float, float, float] = (1.0, 1.0, 0.01)) -> TunableSS:
    """C(s) = kp + ki / s + kd n s / (s + n) on the error (``design.pid``'s form; ``n`` rad/s, tuned too when
    ``tune_n``). States: the integrator and the derivative filter. ``dt``: Tustin at that sample time (s)."""
    kp, ki, kd = (_gain(k, v) for k, v in zip(("kp", "ki", "kd"), init, strict=True))
    nn = _filter(n, tune_n)
    block = TunableSS([[0.0, 0.0], [0.0, -nn]], [[1.0], [1.0]], [[ki, -kd * nn * nn]], [[kp + kd * nn]],
                      inputs=("e",), name="pid")
    return _maybe_discrete(block, dt)


def pdf_block(*, n: float = 100.0, tune_n: bool = False, dt: float | None = None,
              init: tuple[float, float] = (1.0, 0.01)) -> TunableSS:
    """C(s) = kp + kd n s / (s + n): PD with a filtered derivative, no integrator."""
    kp, kd = (_gain(k, v) for k, v in zip(("kp", "kd"), init, strict=True))
    nn = _filter(n, tune_n)
    block = TunableSS([[-nn]], [[1.0]], [[-kd * nn * nn]], [[kp + kd * nn]], inputs=("e",), name="pdf")
    return _maybe_discrete(block, dt)


def pi_d_block(*, n: float = 100.0, tune_n: bool = False, dt: float | None = None,
               init: tuple[float, float, float] = (1.0, 1.0, 0.01)) -> TunableSS:
    """u = (kp + ki / s) (r - y) - kd n s / (s + n) y: PI on the error, derivative on the measurement only (no
    derivative kick on reference steps). Inputs ``("r", "y")``."""
    kp, ki, kd = (_gain(k, v) for k, v in zip(("kp", "ki", "kd"), init, strict=True))
    nn = _filter(n, tune_n)
    block = TunableSS([[0.0, 0.0], [0.0, -nn]], [[1.0, -1.0], [0.0, 1.0]], [[ki, kd * nn * nn]],
                      [[kp, -kp - kd * nn]], inputs=("r", "y"), name="pi-d")
    return _maybe_discrete(block, dt)


def cascade_block(*, n: float = 100.0, tune_n: bool = False, feedforward: bool = False, dt: float | None = None,
                  init: dict | None = None) -> TunableSS:
    """Angle-P around a rate PID: rate set-point q_sp = kp_angle (r - y); u = kp_rate e_q + ki_rate / s e_q +
    kd_rate n s / (s + n) e_q (+ kff q_sp when ``feedforward``) with e_q = q_sp - rate. The D-term low-pass is
    the filter at ``n`` rad/s (tuned too when ``tune_n``). Inputs ``("r", "y", "rate")``: the plant must give
    the body rate as a second output."""
    vals = {"kp_angle": 4.0, "kp_rate": 0.1, "ki_rate": 0.1, "kd_rate": 0.001, "kff": 0.01}
    if init:
        unknown = set(init) - set(vals)
        if unknown:
            raise ValueError(f"init: unknown cascade gain(s) {sorted(unknown)}")
        vals.update(init)
    ka, kp, ki, kd = (_gain(k, vals[k]) for k in ("kp_angle", "kp_rate", "ki_rate", "kd_rate"))
    nn = _filter(n, tune_n)
    # e_q = ka r - ka y - rate, as a row over the inputs (r, y, rate)
    eq = [ka, -ka, -1.0]
    Drow = [(kp + kd * nn) * v for v in eq]
    if feedforward:
        kff = _gain("kff", vals["kff"])
        Drow[0] = Drow[0] + kff * ka
        Drow[1] = Drow[1] - kff * ka
    block = TunableSS([[0.0, 0.0], [0.0, -nn]], [eq, eq], [[ki, -kd * nn * nn]], [Drow],
                      inputs=("r", "y", "rate"), name="cascade")
    return _maybe_discrete(block, dt)
