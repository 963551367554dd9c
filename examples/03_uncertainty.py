"""Step 3, uncertainty: the spread between the flights' models as a multiplicative cover W over the excited band.

    python examples/03_uncertainty.py [--axis pitch] [--order 2]

MATLAB: ``ucover`` (and ``usample`` to draw plants G0 (1 + W Delta) from it).
"""

from __future__ import annotations

import argparse

import control as ct
import numpy as np
from quadhinf import datasets, ident, uncertainty


def main(argv: list[str] | None = None) -> tuple[ct.TransferFunction, ct.TransferFunction]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--axis", default="pitch", choices=["roll", "pitch"])
    parser.add_argument("--order", type=int, default=2, help="order of the cover W")
    args = parser.parse_args(argv)

    flights = datasets.paper_flights(args.axis, seed=0)
    best = ident.fit_tf(flights, poles=range(2, 5), zeros=range(0, 3)).best()
    _, G0 = ident.select_nominal(best)

    # Only the band the chirps excited: beyond it the fits are extrapolations.
    lo, hi = ident.estimate_frf(flights[0]).band
    omega = np.logspace(np.log10(lo), np.log10(hi), 200)
    spread = uncertainty.profiles(best, G0, omega)            # |G_i / G0 - 1|, (n_models, n_omega)
    W = uncertainty.cover(best, G0, order=args.order, omega=omega)
    gap = np.abs(W(1j * omega)) - spread.max(axis=0)
    print(f"largest relative deviation {spread.max():.3f}; W = {W}")
    print(f"|W| covers every profile: {bool(gap.min() >= -1e-9)} (tightness {W.tightness})")
    return G0, W


if __name__ == "__main__":
    main()
