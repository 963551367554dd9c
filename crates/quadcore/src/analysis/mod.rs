//! See the crate docs.
pub mod hinfnorm;
pub mod mu;
pub mod ssv;
mod ssv_lower;
mod ssv_upper;
