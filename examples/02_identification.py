"""Step 2, identification: frequency responses, every (poles, zeros) structure on every flight, the nominal model.

    python examples/02_identification.py [--axis pitch] [--flights N]

MATLAB: ``tfestimate`` / ``spa`` (frequency response), ``delayest``, ``tfest`` for each structure, ``compare``.
"""

from __future__ import annotations

import argparse

import control as ct
from quadhinf import datasets, ident


def main(argv: list[str] | None = None) -> tuple[list[ct.TransferFunction], int, ct.TransferFunction]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--axis", default="pitch", choices=["roll", "pitch"])
    parser.add_argument("--flights", type=int, default=8, help="how many of the embedded flights to use")
    args = parser.parse_args(argv)

    flights = datasets.paper_flights(args.axis, seed=0)[: args.flights]
    frf = ident.estimate_frf(flights[0])
    lo, hi = frf.band
    print(f"FRF of {flights[0].name}: {frf.omega.size} frequencies, band {lo:.2f}..{hi:.1f} rad/s, "
          f"median coherence {float(sorted(frf.coherence)[frf.coherence.size // 2]):.3f}")

    # All structures on all flights in one parallel Rust call, judged by the simulated fit (MATLAB compare).
    table = ident.fit_tf(flights, poles=range(2, 5), zeros=range(0, 3))
    print(f"{len(table.rows)} fits")
    best = table.best()                       # one TransferFunction per flight: stable, minimum phase
    for i, (f, G) in enumerate(zip(flights, best, strict=True)):
        top = max(r.fit_percent for r in table.rows if r.index == i)
        print(f"  {f.name}: best {len(G.poles())} poles / {len(G.zeros())} zeros, top fit {top:.2f} %")
    i0, G0 = ident.select_nominal(best)       # nearest the median frequency response
    print(f"nominal: flight {i0}, poles {G0.poles().round(2)}")
    return best, i0, G0


if __name__ == "__main__":
    main()
