"""Simulation: the nonlinear attitude simulator (compiled core) and Monte-Carlo runs of the uncertain loop."""

from quadhinf._core import FlightSim
from quadhinf.sim.flight import Airframe, Wind, coupling, linear_frf, simulate_flight

__all__ = ["Airframe", "FlightSim", "Wind", "coupling", "linear_frf", "simulate_flight"]
