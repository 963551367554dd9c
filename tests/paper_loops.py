"""The paper's loops as the mu tests pose them: the printed plant, weights and H-inf controller of an axis."""

from __future__ import annotations

import numpy as np
from quadhinf import paper


def paper_problem(axis: str):
    """(G, W, K, Ws) of ``axis``: nominal plant, uncertainty weight, the printed H-inf controller and the corrected
    sensitivity weight at the paper's gain a (Wu is ``paper.WU``)."""
    return (paper.nominal_model(axis), paper.uncertainty_weight(axis), paper.hinf_controller(axis),
            paper.sensitivity_weight_corrected(paper.A_GAIN[axis]))


def response(sys, omega) -> np.ndarray:
    """sys(j omega) as a 1-D complex array (omega in rad/s)."""
    return np.asarray(sys(1j * np.asarray(omega)), dtype=complex).reshape(-1)
