//! See the crate docs.
pub mod hinfnorm;
