"""Step 1, flight data: the embedded chirp campaign, one simulated flight, CSV round trip, or your own log.

    python examples/01_flight_data.py [--out DIR] [--log FLIGHT.ulg|.BIN|.bbl --axis pitch]

MATLAB: ``iddata`` objects from logged signals.
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile

import numpy as np
from quadhinf import Experiment, datasets, io, sim


def main(argv: list[str] | None = None) -> list[Experiment]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=None, help="directory for the CSV (default: a temp dir)")
    parser.add_argument("--log", type=pathlib.Path, default=None, help="a PX4 ULog, ArduPilot .BIN or Betaflight log")
    parser.add_argument("--axis", default="pitch", choices=["roll", "pitch"])
    args = parser.parse_args(argv)
    out = args.out or pathlib.Path(tempfile.mkdtemp(prefix="quadhinf-ex1-"))
    out.mkdir(parents=True, exist_ok=True)

    # The embedded campaign: chirp flights of the nonlinear simulator, deterministic per seed.
    flights = datasets.paper_flights(args.axis, seed=0)
    for f in flights[:3]:
        peak = np.degrees(np.abs(f.reference).max())
        print(f"{f.name}: {f.duration:.1f} s at {f.fs:.0f} Hz, reference peak {peak:.1f} deg")

    # One flight of the simulator under any reference: a 2 s doublet of 5 deg.
    t = np.arange(0.0, 4.0, 1 / 500)
    doublet = np.radians(5.0) * (((t > 1) & (t < 2)).astype(float) - ((t > 2) & (t < 3)).astype(float))
    flight = sim.simulate_flight(doublet, axis=args.axis, fs=500.0, seed=1, name="doublet")
    print(f"doublet: output peak {np.degrees(np.abs(flight.output).max()):.2f} deg")

    # CSV round trip (times exact, signals to 10 significant digits).
    path = io.write_csv(flight, out / "doublet.csv")
    back = io.read_csv(path)
    assert np.allclose(back.output, flight.output, rtol=1e-9, atol=1e-12)
    print(f"wrote and read back {path}")

    if args.log is not None:
        # A real log: parse once, find the excited windows, cut the experiment from the first.
        log = io.open_log(args.log)
        windows = io.find_excitation(log, args.axis)
        print(f"{args.log.name}: firmware {log.firmware}, excitation windows {windows}")
        if windows:
            flights.append(log.experiment(args.axis, t0=windows[0][0], t1=windows[0][1]))
    return flights


if __name__ == "__main__":
    main()
