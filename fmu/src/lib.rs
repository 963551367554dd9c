//! quadfmu: one FMI 2.0 co-simulation library serving both quadhinf FMUs. Which model it runs (the discrete
//! controller or the continuous or discrete plant) and its coefficients come from the FMU's `resources/model.txt`, so the
//! same binary is shipped as `binaries/<platform>/<modelIdentifier>.so` in every exported FMU.
//!
//! - `fmi2_types`: the C types of the standard headers
//! - `state_machine`: the co-simulation state machine (which call is allowed when)
//! - `resources`: resource-location URIs and the model file
//! - `model`, `model_controller`, `model_plant`: the models behind the FMI variables
//! - `instance`: one instance's clock, variables and saved FMU states
//! - `logging`: messages to the importer's logger
//! - `exports`: the 44 `extern "C"` FMI functions (the model-exchange ones refuse)

pub mod exports;
pub mod fmi2_types;
pub mod instance;
pub mod logging;
pub mod model;
pub mod model_controller;
pub mod model_plant;
pub mod resources;
pub mod state_machine;
