"""The numbers printed in the paper ("System Identification and H-inf-based Control of Quadrotor Attitude").

These are the paper's published models, weights and controllers, used as the reference the computations are
compared against (tests, ``quadhinf reproduce``'s table). Nothing here is used to produce a result.
"""

from __future__ import annotations

import control as ct

s = ct.tf("s")


def _axis(axis: str) -> str:
    from quadhinf._validate import as_axis

    return as_axis(axis)


def nominal_model(axis: str) -> ct.TransferFunction:
    """Printed nominal closed-inner-loop model, reference angle -> angle (eq. 2.7)."""
    if _axis(axis) == "pitch":
        return 1547.4 / ((s + 5.373) * (s**2 + 10.12 * s + 390.4))
    return 2049.8 / ((s + 6.764) * (s**2 + 19.03 * s + 426.2))


def uncertainty_weight(axis: str) -> ct.TransferFunction:
    """Printed multiplicative uncertainty weight W."""
    if _axis(axis) == "pitch":
        return 1659.6 * (s**2 + 2.868 * s + 60.44) / ((s + 2.477e4) * (s + 9.678))
    return 1.9017 * (s**2 + 3.813 * s + 91.61) / (s**2 + 43.53 * s + 545.3)


#: The performance gain ``a`` of the sensitivity weight chosen in the paper.
A_GAIN = {"pitch": 0.88, "roll": 0.92}
#: Optimal gamma reported in the paper.
GAMMA_OPT = {"pitch": 0.9929, "roll": 0.9925}
#: Control-effort weight.
WU = 0.05
#: Ideal closed loop from ts = 0.3 s, Mp = 1e-6.
T_IDEAL = 247.3 / (s**2 + 30.67 * s + 247.3)


def sensitivity_weight_printed(a: float) -> ct.TransferFunction:
    """Eq. 3.18 exactly as printed (it loses the low-frequency gain; see REFERENCE.md)."""
    return a * (s**2 + 30.67 * s + 247.3) / ((s + 1000) * (s + 30.67) * (s + 0.001))


def sensitivity_weight_corrected(a: float) -> ct.TransferFunction:
    """Eq. 3.18 with the gain of a / S_id restored at low frequency (factor 1000)."""
    return 1000.0 * sensitivity_weight_printed(a)


#: PID gains used in the paper's simulations (section 4.2).
PID_GAINS = {"roll": (1.18, 10.6, 0.0329), "pitch": (1.01, 10.2, 0.0132)}


def hinf_controller(axis: str) -> ct.TransferFunction:
    """Printed 8th-order H-inf controller (section 3)."""
    if _axis(axis) == "pitch":
        num = (3.3227e05 * (s + 2.477e04) * (s + 461.2) * (s + 50.77) * (s + 9.678) * (s + 5.373)
               * (s**2 + 10.12 * s + 390.4))
        den = ((s + 2.477e04) * (s + 1.673e04) * (s + 1000) * (s + 30.67) * (s + 8.082) * (s + 0.001)
               * (s**2 + 80.13 * s + 3556))
    else:
        num = (4.3173e06 * (s + 371.5) * (s + 59.89) * (s + 6.764) * (s**2 + 43.53 * s + 545.3)
               * (s**2 + 19.03 * s + 426.2))
        den = ((s + 2.175e05) * (s + 1000) * (s + 30.67) * (s + 27.95) * (s + 19.41) * (s + 0.001)
               * (s**2 + 80.99 * s + 3749))
    return num / den


def reduced_controller(axis: str) -> ct.TransferFunction:
    """Printed 6th-order reduced H-inf controller (section 4.1)."""
    if _axis(axis) == "pitch":
        num = 3.3227e05 * (s + 461.5) * (s + 45.87) * (s + 5.903) * (s**2 + 9.836 * s + 388.1)
        den = (s + 1.673e04) * (s + 1000) * (s + 25.13) * (s + 0.001) * (s**2 + 79.66 * s + 3577)
    else:
        num = 4.3173e06 * (s + 371.8) * (s + 53.33) * (s + 7.035) * (s**2 + 18.34 * s + 428.1)
        den = (s + 2.175e05) * (s + 1000) * (s + 27.87) * (s + 0.001) * (s**2 + 80.84 * s + 3820)
    return num / den


def chirp_band_hz() -> tuple[float, float]:
    """Excitation band of the identification chirps (Hz)."""
    return (0.05, 5.0)


def chirp_amplitude_deg() -> tuple[float, float]:
    """Amplitude range of the identification chirps (deg)."""
    return (5.0, 11.0)


#: Number of chirp flights per axis.
N_FLIGHTS = {"pitch": 8, "roll": 9}

__all__ = [
    "A_GAIN", "GAMMA_OPT", "N_FLIGHTS", "PRINTED", "RECOMPUTED", "SPEED",
    "PID_GAINS", "T_IDEAL", "WU", "chirp_amplitude_deg", "chirp_band_hz",
    "hinf_controller", "nominal_model", "reduced_controller", "sensitivity_weight_corrected",
    "sensitivity_weight_printed", "uncertainty_weight",
]


# The report compares these with its own computed numbers; they are displayed and subtracted, never used to
# produce a result.
# Values that REFERENCE.md recomputed from the printed models with python-control 0.10.2 + slycot 0.7.1.
RECOMPUTED = {
    "gamma_corrected": {"pitch": 0.9926, "roll": 0.9925},
    "gamma_printed_ws": {"pitch": 0.4231, "roll": 0.3268},
    "W0T0_printed_ws": {"pitch": 0.418},
    "printed_ws_sse": {"pitch": 0.25},
    "printed_ws_settling": {"pitch": 5.0},
    # REFERENCE.md gives these as ||[WsS; WuU; WT]||inf; they are the peaks of |Wu U| alone (the stack peaks at
    # 0.9929 / 0.9927 at low frequency, the paper's gamma_opt): the table shows both
    "published8_norm": {"pitch": 0.943, "roll": 0.988},
    "published8_overshoot": {"pitch": 1.7, "roll": 0.56},
    "published8_settling": {"pitch": 0.317, "roll": 0.322},
    "published8_max_WT": {"pitch": 0.418, "roll": 0.319},
    "published6_overshoot": {"pitch": 1.4, "roll": 0.41},
    "published6_settling": {"pitch": 0.317, "roll": 0.322},
    "pid_overshoot": {"pitch": 10.1, "roll": 4.1},
    "pid_settling": {"pitch": 0.93, "roll": 0.70},
    "pid_max_WT": {"pitch": 0.747},
    "pid_max_WT_omega": {"pitch": 18.9},
    "T_id_zeta": 0.9751,
    "T_id_wn": 15.73,
}
# Printed in the paper's text (section 3 and 4.2) beyond quadhinf.paper's constants.
PRINTED = {
    "max_WT": {"pitch": 0.42},
    "hinf_overshoot_sim": {"pitch": 1.0, "roll": 0.1},
    "hinf_settling_sim": 0.35,
    "comparator_overshoot_sim": 10.0,
    "comparator_settling_sim": 1.0,
    "T_id_wn2": 247.3,
    "T_id_2zeta_wn": 30.67,
    "K_order": 8,
    "K6_order": 6,
    "rate_hz": 1000.0,
}
# What a user would pick instead, same machine kind (REFERENCE.md, "Speed"): seconds per unit of work.
SPEED = {
    "forced_response_run_s": 9e-3,
    "numpy_step_s": 2.9e-6,
    "vectorfitting_fit_s": 13e-3,
    "hinfsyn_s": 0.06,
}
