//! The controller FMU: inputs `reference` and `measurement`, output `command`, stepping the runtime's discrete
//! controller `quadcore::runtime::Controller` (u = K (reference - measurement), clamped to [u_min, u_max] with
//! conditional-integration anti-windup) once per tick, so it computes exactly what `quadhinf.runtime.Controller`
//! computes from the same matrices.

use crate::model::Model;
use crate::resources::ModelSpec;
use quadcore::lti::TimeBase;
use quadcore::runtime::Controller;

pub struct ControllerModel {
    ctrl: Controller,
    dt: f64,
    r: f64,
    y: f64,
    /// Output at the current state and inputs, computed on first read after a change.
    cached: Option<f64>,
}

impl ControllerModel {
    pub fn new(spec: &ModelSpec) -> Result<ControllerModel, String> {
        let TimeBase::Discrete(dt) = spec.model.time() else {
            return Err("a controller must be discrete".into());
        };
        if spec.model.inputs() != 1 {
            return Err(format!(
                "a controller has one (error) input, got {}",
                spec.model.inputs()
            ));
        }
        let ctrl = Controller::from_model(&spec.model, spec.u_min, spec.u_max)
            .map_err(|e| format!("controller coefficients rejected: {e}"))?;
        Ok(ControllerModel {
            ctrl,
            dt,
            r: 0.0,
            y: 0.0,
            cached: None,
        })
    }
}

impl Model for ControllerModel {
    fn variable_names(&self) -> &'static [&'static str] {
        &["reference", "measurement", "command"]
    }

    fn input(&self, i: usize) -> f64 {
        if i == 0 {
            self.r
        } else {
            self.y
        }
    }

    fn set_input(&mut self, i: usize, value: f64) {
        if i == 0 {
            self.r = value;
        } else {
            self.y = value;
        }
        self.cached = None;
    }

    fn output(&mut self) -> f64 {
        if let Some(u) = self.cached {
            return u;
        }
        // `step` both returns u_k and advances the state: step a copy, so reading has no side effect and gives
        // exactly what the next tick will apply (anti-windup included).
        let u = self.ctrl.clone().step(self.r, self.y);
        self.cached = Some(u);
        u
    }

    fn timing(&self) -> TimeBase {
        TimeBase::Discrete(self.dt)
    }

    /// One tick (`h` is always this controller's dt).
    fn advance(&mut self, _h: f64) -> Result<(), String> {
        self.ctrl.step(self.r, self.y);
        self.cached = None;
        Ok(())
    }

    fn reset(&mut self) {
        self.ctrl.reset();
        self.r = 0.0;
        self.y = 0.0;
        self.cached = None;
    }

    fn state(&self) -> Vec<f64> {
        self.ctrl.state()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), String> {
        self.cached = None;
        self.ctrl.set_state(state).map_err(|e| e.to_string())
    }

    fn state_len(&self) -> usize {
        self.ctrl.order()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::resources::parse;

    fn spec(u_max: f64) -> ModelSpec {
        // x+ = 0.5 x + e, u = 2 x + 0.5 e
        parse(&format!(
            "quadfmu 2\nkind controller\nguid g\ntime discrete\ndt 0.001\nstates 1\ninputs 1\na 0.5\nb 1\nc 2\nd 0.5\n\
             u_min -inf\nu_max {u_max}\n"
        ))
        .unwrap()
    }

    #[test]
    fn reading_the_output_has_no_side_effect() {
        let mut m = ControllerModel::new(&spec(f64::INFINITY)).unwrap();
        m.set_input(0, 1.0);
        m.set_input(1, 0.25); // e = 0.75
        assert_eq!(m.output(), 0.375);
        assert_eq!(m.output(), 0.375);
        m.advance(1e-3).unwrap(); // x = 0.75
        assert_eq!(m.output(), 2.0 * 0.75 + 0.375);
        m.advance(1e-3).unwrap(); // x = 0.375 + 0.75
        assert!((m.output() - (2.0 * 1.125 + 0.375)).abs() < 1e-12);
        let s = m.state();
        m.advance(1e-3).unwrap();
        let after = m.output();
        m.set_state(&s).unwrap();
        m.advance(1e-3).unwrap();
        assert_eq!(m.output(), after);
    }

    #[test]
    fn clamps_and_resets() {
        let mut m = ControllerModel::new(&spec(1.0)).unwrap();
        m.set_input(0, 10.0);
        assert_eq!(m.output(), 1.0);
        m.advance(1e-3).unwrap();
        m.reset();
        assert_eq!((m.state(), m.input(0), m.output()), (vec![0.0], 0.0, 0.0));
        assert!(m.set_state(&[]).is_err());
    }
}
