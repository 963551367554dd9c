//! The discrete controller that runs at 1 kHz: realisation, stepping, anti-windup and embedded C export.

pub mod c_export;
pub mod controller;
pub mod roots;
pub mod sections;

pub use controller::{Controller, Controller32, ControllerT, Real};
