"""Simulation: the nonlinear attitude simulator (compiled core) and Monte-Carlo runs of the uncertain loop."""

from quadhinf.sim.flight import (
    Airframe,
    FlightSim,
    Wind,
    coupling,
    fly_rate_controller,
    linear_frf,
    simulate_flight,
)
from quadhinf.sim.monte_carlo import MonteCarloResult, monte_carlo, monte_carlo_nonlinear

__all__ = [
    "Airframe", "FlightSim", "MonteCarloResult", "Wind", "coupling", "fly_rate_controller", "linear_frf", "monte_carlo",
    "monte_carlo_nonlinear", "simulate_flight",
]
