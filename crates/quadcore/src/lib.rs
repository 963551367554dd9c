//! quadcore: the pure-Rust numerical core of quadhinf.
//!
//! - `sim`: the nonlinear attitude simulator and Monte-Carlo runs of the uncertain loop
//! - `ident`: frequency-response estimation and batch transfer-function fitting
//! - `runtime`: the discrete controller that runs at 1 kHz
//! - `analysis`: H-inf norms and structured singular values
//! - `design`: fixed-structure H-inf tuning of tunable controller blocks
//! - `lti`: the one state-space model type every module takes
//! - `linalg`: eigenvalues, balancing, the matrix exponential, the complex alias and the SIMD dispatch
//! - `golden`: the golden-section search
//! - `blackbox`: the Betaflight / INAV / Cleanflight blackbox log decoder
//! - `logscan`: the message walks of DataFlash and ULog logs

pub mod analysis;
pub mod blackbox;
pub mod design;
pub mod error;
pub mod golden;
pub mod ident;
pub mod linalg;
pub mod logscan;
pub mod lti;
pub mod runtime;
pub mod sim;

pub use error::{QuadError, Result};
