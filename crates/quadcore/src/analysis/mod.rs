//! See the crate docs.
pub mod mu;
