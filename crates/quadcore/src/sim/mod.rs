//! See the crate docs.

pub mod lti;
