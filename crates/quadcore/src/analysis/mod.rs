//! See the crate docs.
pub mod hinfnorm;
pub mod mu;
