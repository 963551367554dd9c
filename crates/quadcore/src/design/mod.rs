//! Controller design in the core: fixed-structure H-inf tuning (`hinfstruct`) on tunable blocks
//! (`tunable`) by nonsmooth BFGS (`nonsmooth`).
pub mod hinfstruct;
pub mod nonsmooth;
pub mod tunable;
