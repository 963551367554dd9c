"""Type stub of ``quadhinf._core``, the compiled Rust core (crates/quadhinf-py). Checked against the compiled module
by ``tests/test_core_stub.py``: every public name here exists there and vice versa, with the same parameters.

Conventions (``crates/quadhinf-py/src/conversion.rs``):

- arrays are float64 numpy arrays (1-D unless said otherwise); any sequence of numbers is accepted too;
- a model crosses as the tuple ``Model = (A, B, C, D)``: A (n, n); B (n,) or (n, m); C (n,) or (p, n); D a number
  or (p, m) (``quadhinf._lti.siso_arrays`` / ``matrices`` build it); its time base is a separate ``dt`` (None or
  omitted: continuous; a sample time in s: discrete);
- wrong types raise ``TypeError``, wrong values ``ValueError`` naming the argument, numerical breakdowns
  ``RuntimeError``, Ctrl-C during a long run ``KeyboardInterrupt``;
- results that are records come back as dicts with exactly the keys of the ``TypedDict`` schemas below.
"""

from collections.abc import Callable, Sequence
from typing import Literal, TypedDict

import numpy as np
from numpy.typing import NDArray

__version__: str

Array = NDArray[np.float64] | Sequence[float]
Matrix = NDArray[np.float64]
Model = tuple[Matrix, Array | Matrix, Array | Matrix, float | Matrix]
Hold = Literal["zoh", "foh"]
# the SISO uncertain loop of analysis.mu: keys "G", "K", "W", "Ws", "Wu", one time base
LoopModels = dict[Literal["G", "K", "W", "Ws", "Wu"], Model]

# ------------------------------------------------------------------------------------------------ result schemas

class SsvBounds(TypedDict):
    upper: NDArray[np.float64]  # (n_freq,)
    lower: NDArray[np.float64]  # (n_freq,)
    delta: NDArray[np.complex128]  # (n_freq, n, n) destabilising perturbation, sigma_max = 1 / lower
    d: NDArray[np.complex128]  # (n_freq, n, n) D scaling of the upper bound
    g: NDArray[np.complex128]  # (n_freq, n, n) G scaling of the upper bound

class Frf(TypedDict):
    omega: NDArray[np.float64]  # rad/s
    response: NDArray[np.complex128]
    coherence: NDArray[np.float64]
    ref_power: NDArray[np.float64]
    band_hz: tuple[float, float]
    averaging: Literal["periods", "welch"]
    n_averages: int
    segment: int

class TfFit(TypedDict):
    num: NDArray[np.float64]  # descending powers of s
    den: NDArray[np.float64]
    poles: NDArray[np.complex128]
    zeros: NDArray[np.complex128]
    delay: float  # s
    cost: float
    vf_iterations: int
    lm_iterations: int
    converged: bool
    reason: str
    uncertainty: object  # parameter uncertainty of the fit

# (lag sums, head, tail, samples) of a residual: see ident_lags_sse
ResidualLags = tuple[list[float], list[float], list[float], int]

class _FitRowBase(TypedDict):
    index: int
    n_poles: int
    n_zeros: int
    error: str | None  # the fit's error, None when it succeeded
    fit_percent: float  # NaN without a record or when the simulation failed
    fit_percent_error: str | None
    frf_error: float
    # (lag sums 0..=L, first L and last L samples, length) of the simulation error, with residual_lags = L > 0
    # and a record; None otherwise or when the model cannot be simulated
    residual_lags: ResidualLags | None


class FitRow(_FitRowBase, total=False):
    # present when ``error`` is None (the keys of TfFit)
    num: NDArray[np.float64]
    den: NDArray[np.float64]
    poles: NDArray[np.complex128]
    zeros: NDArray[np.complex128]
    delay: float
    cost: float
    vf_iterations: int
    lm_iterations: int
    converged: bool
    reason: str
    uncertainty: object

class DelayEstimate(TypedDict):
    delay: float  # s
    lag: int
    dt: float
    impulse: NDArray[np.float64]
    threshold: float

class PhaseDelay(TypedDict):
    delay: float  # s
    n_poles: int
    n_zeros: int
    cost: float
    grid: NDArray[np.float64]
    profile: NDArray[np.float64]

class MuCurves(TypedDict):
    robust_stability: NDArray[np.float64]
    rp_upper: NDArray[np.float64]
    rp_lower: NDArray[np.float64]
    d_scale: NDArray[np.float64]
    nominal_performance: NDArray[np.float64]

class RunSettings(TypedDict):
    # what both kinds of Monte-Carlo run share (sim.monte_carlo._run_settings builds it)
    horizon: float  # s
    dt: float  # s
    disturbance: float
    disturbance_time: float | None  # s; None: horizon / 2
    noise: float
    seed: int
    u_limits: tuple[float, float] | None
    keep: int  # runs whose traces are kept

class McTrace(TypedDict):
    index: int
    r: NDArray[np.float64]
    y: NDArray[np.float64]
    u: NDArray[np.float64]

class McColumns(TypedDict):
    overshoot: NDArray[np.float64]  # percent
    settling_time: NDArray[np.float64]  # s
    iae: NDArray[np.float64]
    u_peak: NDArray[np.float64]
    disturbance_peak: NDArray[np.float64]
    stable: NDArray[np.bool_]
    delta_kind: NDArray[np.uint8]
    delta_gain: NDArray[np.float32]
    delta_corner: NDArray[np.float32]
    traces: list[McTrace]

class _FlightRecord(TypedDict):
    motors: NDArray[np.float64]  # (samples, 4) motor commands after the limits
    t: NDArray[np.float64]  # s

class Flight(_FlightRecord):
    ref_roll: NDArray[np.float64]
    ref_pitch: NDArray[np.float64]
    roll: NDArray[np.float64]
    pitch: NDArray[np.float64]
    yaw: NDArray[np.float64]
    true_roll: NDArray[np.float64]
    true_pitch: NDArray[np.float64]
    cmd_roll: NDArray[np.float64]
    cmd_pitch: NDArray[np.float64]

class RateFlight(_FlightRecord):
    # the flown axis, one sample per controller period
    rate_ref: NDArray[np.float64]  # rad/s
    rate: NDArray[np.float64]  # rad/s, the gyro (the controller's measurement)
    true_rate: NDArray[np.float64]  # rad/s
    true_angle: NDArray[np.float64]  # rad
    command: NDArray[np.float64]  # the controller's output, before the disturbance and the mixer

class BlackboxLog(TypedDict):
    names: list[str]  # "time" (us) first, then the main-frame fields
    values: NDArray[np.float64]  # (frames, fields), raw firmware units
    ended: bool
    corrupt_frames: int
    bytes_read: int
    bytes_total: int
    resumes: int

class DataflashWalk(TypedDict):
    offsets: NDArray[np.uint64]  # byte offset of every message
    types: NDArray[np.uint8]
    skipped: int  # bytes
    skip_places: int
    first_skip: int | None
    cut_short: tuple[int, int, int] | None  # (offset, type, length) of a last message past the end

Progress = Callable[[int, int], object]
Params = dict[str, float | Sequence[float]]  # airframe parameter overrides (see airframe_defaults)
Record = tuple[Array, Array, float]  # (u, y, dt)

# ------------------------------------------------------------------------------------------------------- runtime

class RuntimeController:
    """A discrete controller u = K (r - y): a cascade of second-order sections with output limits."""

    def __new__(
        cls, k: Model, dt: float, u_min: float, u_max: float, precision: Literal["f32", "f64"] = "f64"
    ) -> RuntimeController: ...
    def step(self, r: float, y: float) -> float: ...
    def run(self, reference: Array, measurement: Array) -> NDArray[np.float64]: ...
    def reset(self) -> None: ...
    def state(self) -> NDArray[np.float64]: ...
    def set_state(self, state: Array) -> None: ...
    @property
    def order(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def limits(self) -> tuple[float, float]: ...
    @property
    def precision(self) -> Literal["f32", "f64"]: ...
    @property
    def n_sections(self) -> int: ...
    def sections(self) -> tuple[float, list[tuple[int, list[float], list[float], list[float], float]]]: ...
    def to_state_space(self) -> tuple[list[float], list[float], list[float], float]: ...
    def c_code(self, name: str, precision: Literal["f32", "f64"]) -> tuple[str, str]: ...

# ------------------------------------------------------------------------------------------------------ analysis

def hinfnorm(sys: Model, dt: float | None = None, tol: float = 1e-10) -> tuple[float, float, bool]: ...
def mu_loop(models: LoopModels, omega: Array, dt: float | None = None) -> MuCurves: ...
def closed_loop_poles(g: Model, k: Model) -> NDArray[np.complex128]: ...
def ssv(
    m: NDArray[np.complex128], blocks: Sequence[tuple[Literal["real", "complex", "repeated_complex"], int]]
) -> SsvBounds: ...
def mixed_loop_matrices(
    models: LoopModels, omega: Array, spread: float, dt: float | None = None
) -> NDArray[np.complex128]: ...

class HinfStructProblem:
    """Fixed-structure H-inf tuning of a tunable block on generalized plants (quadcore::design::hinfstruct)."""

    def __new__(
        cls,
        plants: Sequence[tuple[Array, Array, Array, Array, int, int, float | None]],
        code: Array,
        a: Array,
        b: Array,
        value: Array,
        names: Sequence[str],
        shape: tuple[int, int, int],
        ea: Array,
        eb: Array,
        ec: Array,
        ed: Array,
        lower: Sequence[float],
        upper: Sequence[float],
        per_decade: int = 40,
        omega: Sequence[float] | None = None,
        constraints: Sequence[tuple[int, float, float]] = ...,
        penalty: float = 10.0,
    ) -> HinfStructProblem: ...
    def evaluate(self, theta: Sequence[float]) -> dict: ...
    def solve(
        self, x0: Sequence[float], starts: Sequence[int], *, seed: int = 0, spread: float = 1.0, max_iter: int = 200,
        ftol: float = 1e-9,
    ) -> list[dict]: ...
    def grid(self, i: int) -> NDArray[np.float64]: ...

# ------------------------------------------------------------------------------------------------ identification

def ident_estimate_frf(
    u: Array,
    y: Array,
    dt: float,
    *,
    fmin_hz: float | None = None,
    fmax_hz: float | None = None,
    segment: int | None = None,
    detect_period: bool = True,
    coherence_min: float = 0.5,
    excitation_rel: float = 1e-3,
) -> Frf: ...
def ident_fit_frequency_response(
    omega: Array,
    re: Array,
    im: Array,
    weights: Array,
    n_poles: int,
    n_zeros: int,
    *,
    delay: float = 0.0,
    vf_iterations: int = 30,
    lm_iterations: int = 100,
    tolerance: float = 1e-9,
) -> TfFit: ...
def ident_identify(
    records: Sequence[Record],
    structures: Sequence[tuple[int, int]],
    *,
    frf_options: Sequence[dict[str, object]] | None = None,
    delays: Sequence[float] | None = None,
    hold: Hold = "foh",
    estimate_initial: bool = True,
    vf_iterations: int = 30,
    lm_iterations: int = 100,
    tolerance: float = 1e-9,
    refine_time: int = 0,
    refine_delay: bool = False,
    residual_lags: int = 0,
) -> tuple[list[Frf], list[FitRow]]: ...
def ident_fit_batch(
    items: Sequence[tuple[Array, Array, Array, Array, Record | None, float]],
    structures: Sequence[tuple[int, int]],
    *,
    hold: Hold = "foh",
    estimate_initial: bool = True,
    vf_iterations: int = 30,
    lm_iterations: int = 100,
    tolerance: float = 1e-9,
    refine_time: int = 0,
    refine_delay: bool = False,
    residual_lags: int = 0,
) -> list[FitRow]: ...
def ident_simulate_tf(
    num: Array, den: Array, u: Array, dt: float, *, delay: float = 0.0, hold: Hold = "foh"
) -> NDArray[np.float64]: ...
def ident_fit_percent(
    num: Array,
    den: Array,
    u: Array,
    y: Array,
    dt: float,
    *,
    delay: float = 0.0,
    hold: Hold = "foh",
    estimate_initial: bool = True,
) -> float: ...
def ident_residual(
    num: Array,
    den: Array,
    u: Array,
    y: Array,
    dt: float,
    *,
    delay: float = 0.0,
    hold: Hold = "foh",
    estimate_initial: bool = True,
) -> Array: ...
def ident_whitened_sse(
    models: Sequence[tuple[Array, Array, float]],
    u: Array,
    y: Array,
    dt: float,
    filt: Array,
    *,
    hold: Hold = "foh",
    estimate_initial: bool = True,
) -> list[tuple[float, int] | None]: ...
def ident_lags_sse(lags: ResidualLags, filt: Array) -> tuple[float, int]: ...
def ident_estimate_delay(
    u: Array, y: Array, dt: float, *, decimate: int = 1, max_lag: int = 50, ar_order: int = 10
) -> DelayEstimate: ...
def ident_estimate_delay_frf(
    omega: Array,
    re: Array,
    im: Array,
    weights: Array,
    *,
    max_delay: float = 0.25,
    step: float = 0.008,
    structures: Sequence[tuple[int, int]] | None = None,
    tie: float = 0.1,
) -> PhaseDelay: ...

# ---------------------------------------------------------------------------------------------------- simulation

def airframe_defaults() -> dict[str, float | list[float]]: ...
def airframe_validate(params: Params | None = None) -> None: ...
def simulate_flight(
    t_end: float, ref_roll: Array, ref_pitch: Array, params: Params | None = None, seed: int = 0
) -> Flight: ...
def linear_frf(
    axis: Literal["roll", "pitch"], omega: Array, params: Params | None = None, amplitude: float = 0.01
) -> NDArray[np.complex128]: ...
def fly_rate_controller(
    k: Model,
    dt: float,
    axis: Literal["roll", "pitch"],
    rate_ref: Array,
    disturbance: Array,
    params: Params | None = None,
    seed: int = 0,
) -> RateFlight: ...

class FlightSim:
    """The nonlinear attitude simulator, stepped from Python."""

    def __new__(cls, params: Params | None = None, seed: int = 0) -> FlightSim: ...
    def advance(self, dt: float, ref_roll: float, ref_pitch: float) -> None: ...
    def advance_commanded(self, dt: float, cmd_roll: float, cmd_pitch: float) -> None: ...
    def gyro(self) -> tuple[float, float]: ...
    def angles(self) -> tuple[float, float]: ...
    def true_angles(self) -> tuple[float, float]: ...
    def motor_commands(self) -> list[float]: ...
    def axis_commands(self) -> list[float]: ...
    def rotor_speeds(self) -> list[float]: ...
    def reset(self) -> None: ...
    @property
    def time(self) -> float: ...
    @property
    def internal_step(self) -> float: ...
    @property
    def control_period(self) -> float: ...

def monte_carlo_linear(
    g: Model,
    w: Model,
    k: RuntimeController,
    settings: RunSettings,
    *,
    n: int,
    nominal: bool,
    start: int = 0,
    corner: tuple[float, float] = (1.0, 1000.0),
    progress: Progress | None = None,
    batch: int = 8192,
    check_poles: bool = True,
) -> McColumns: ...
def monte_carlo_nonlinear(
    k: RuntimeController,
    settings: RunSettings,
    *,
    axis: Literal["roll", "pitch"],
    n: int,
    airframe: Params | None = None,
    spread: float = 0.1,
    cog: float = 0.0,
    step: float = 0.1,
    start: int = 0,
    progress: Progress | None = None,
    batch: int = 256,
) -> McColumns: ...

# ------------------------------------------------------------------------------------------------------------ logs

def blackbox_log_starts(data: bytes) -> list[int]: ...
def blackbox_decode(data: bytes, index: int) -> BlackboxLog: ...
def dataflash_walk(data: bytes) -> DataflashWalk: ...
def ulog_walk(data: bytes) -> tuple[int, Literal["complete", "cut", "corrupt"]]: ...

# ------------------------------------------------------------------------------------------------------------- fmu

def fmu_binary() -> bytes: ...
def fmu_platform() -> tuple[str, str]: ...
