//! What the FMI layer needs from a model: held inputs, one output, its timing (sampled or continuous), a copyable
//! state.

use crate::model_controller::ControllerModel;
use crate::model_plant::PlantModel;
use crate::resources::{Kind, ModelSpec};
use quadcore::lti::TimeBase;

/// A single-output model, sampled (ticking every `dt`) or continuous, with its inputs held over each step.
///
/// Value references: `0..n_inputs()` are the inputs in order, `n_inputs()` is the output.
pub trait Model: Send {
    /// Variable names by value reference (inputs first, then the output), as in `modelDescription.xml`.
    fn variable_names(&self) -> &'static [&'static str];
    fn n_inputs(&self) -> usize {
        self.variable_names().len() - 1
    }
    fn input(&self, i: usize) -> f64;
    fn set_input(&mut self, i: usize, value: f64);
    /// The output at the current state and inputs (direct feedthrough included).
    fn output(&mut self) -> f64;
    /// Sampled (the instance ticks it at start + j dt and holds its output between ticks) or continuous.
    fn timing(&self) -> TimeBase;
    /// Advance `h` seconds with the current inputs held: a sampled model by exactly one tick (the instance only
    /// passes its `dt`), a continuous one by any `h > 0`.
    fn advance(&mut self, h: f64) -> Result<(), String>;
    /// Back to the initial state with the inputs at their start values (0).
    fn reset(&mut self);
    /// The internal state (not the inputs), to save and restore FMU states.
    fn state(&self) -> Vec<f64>;
    fn set_state(&mut self, state: &[f64]) -> Result<(), String>;
    fn state_len(&self) -> usize;
}

/// Build the model that the resources describe.
pub fn build(spec: &ModelSpec) -> Result<Box<dyn Model>, String> {
    Ok(match spec.kind {
        Kind::Controller => Box::new(ControllerModel::new(spec)?),
        Kind::Plant => Box::new(PlantModel::new(spec)?),
    })
}
