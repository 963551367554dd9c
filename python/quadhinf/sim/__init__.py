"""Simulation: the nonlinear attitude simulator (compiled core) and Monte-Carlo runs of the uncertain loop."""

from quadhinf.sim.flight import Airframe, FlightSim, Wind, coupling, linear_frf, simulate_flight

__all__ = ["Airframe", "FlightSim", "Wind", "coupling", "linear_frf", "simulate_flight"]
