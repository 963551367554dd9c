//! Nonlinear attitude simulation (`airframe`, `flight`) and its seeded random numbers (`rng`).

pub mod airframe;
pub mod flight;
pub mod monte_carlo;
pub mod rng;
pub mod stability;
pub mod uncertainty_sampling;

pub use airframe::{Airframe, Axis, AxisGains};
pub use flight::{
    fly_rate_controller, linear_frf, simulate, simulate_checked, Flight, FlightSim, RateFlight,
};
pub use rng::Rng;
