//! Nonlinear attitude simulation (`airframe`, `flight`) and its seeded random numbers (`rng`).

pub mod airframe;
pub mod flight;
pub mod monte_carlo;
pub mod rng;
pub mod stability;
pub mod uncertainty_sampling;

pub use airframe::{Airframe, Axis, AxisGains};
pub use flight::{linear_frf, simulate, Flight, FlightSim};
pub use rng::Rng;
