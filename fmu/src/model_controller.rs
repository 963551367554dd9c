//! The controller FMU: inputs `reference` and `measurement`, output `command`, stepping the runtime's discrete
//! controller (u = K (reference - measurement), clamped to [u_min, u_max]) once per internal tick.

use crate::model::Model;
use crate::resources::ModelSpec;
use local::Controller;

pub struct ControllerModel {
    ctrl: Controller,
    r: f64,
    y: f64,
    /// Output at the current state and inputs, computed on first read after a change.
    cached: Option<f64>,
}

impl ControllerModel {
    pub fn new(spec: &ModelSpec) -> Result<ControllerModel, String> {
        if spec.m != 1 || spec.d.len() != 1 {
            return Err(format!(
                "a controller has one (error) input, got {}",
                spec.m
            ));
        }
        let ctrl = Controller::from_state_space(
            &spec.a, &spec.b, &spec.c, spec.d[0], spec.dt, spec.u_min, spec.u_max,
        )
        .map_err(|e| format!("controller coefficients rejected: {e}"))?;
        Ok(ControllerModel {
            ctrl,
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
        // `step` both returns u_k and advances the state; undo the advance so reading has no side effect and the
        // value is exactly what the next `tick` will apply.
        let saved = self.ctrl.state().to_vec();
        let u = self.ctrl.step(self.r, self.y);
        // Restoring a state of the right length cannot fail.
        let _ = self.ctrl.set_state(&saved);
        self.cached = Some(u);
        u
    }

    fn tick(&mut self) {
        self.ctrl.step(self.r, self.y);
        self.cached = None;
    }

    fn reset(&mut self) {
        self.ctrl.reset();
        self.r = 0.0;
        self.y = 0.0;
        self.cached = None;
    }

    fn state(&self) -> Vec<f64> {
        self.ctrl.state().to_vec()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), String> {
        self.cached = None;
        self.ctrl.set_state(state).map_err(|e| e.to_string())
    }

    fn state_len(&self) -> usize {
        self.ctrl.state().len()
    }
}

/// A discrete state-space controller with the runtime's interface, used until `quadcore::runtime::Controller`
/// is available: x+ = A x + B e, u = sat(C x + D e), e = r - y.
mod local {
    pub struct Controller {
        n: usize,
        a: Vec<f64>,
        b: Vec<f64>,
        c: Vec<f64>,
        d: f64,
        u_min: f64,
        u_max: f64,
        x: Vec<f64>,
        x_next: Vec<f64>,
    }

    impl Controller {
        pub fn from_state_space(
            a: &[f64],
            b: &[f64],
            c: &[f64],
            d: f64,
            dt: f64,
            u_min: f64,
            u_max: f64,
        ) -> Result<Controller, String> {
            let n = b.len();
            if a.len() != n * n || c.len() != n {
                return Err(format!(
                    "inconsistent sizes: a {}, b {}, c {}",
                    a.len(),
                    b.len(),
                    c.len()
                ));
            }
            if !(dt.is_finite() && dt > 0.0) {
                return Err(format!("dt must be positive, got {dt}"));
            }
            if u_min.is_nan() || u_max.is_nan() || u_min > u_max {
                return Err(format!("need u_min <= u_max, got {u_min}, {u_max}"));
            }
            Ok(Controller {
                n,
                a: a.to_vec(),
                b: b.to_vec(),
                c: c.to_vec(),
                d,
                u_min,
                u_max,
                x: vec![0.0; n],
                x_next: vec![0.0; n],
            })
        }

        pub fn step(&mut self, r: f64, y: f64) -> f64 {
            let e = r - y;
            let cx: f64 = self.c.iter().zip(&self.x).map(|(c, x)| c * x).sum();
            let u = (cx + self.d * e).clamp(self.u_min, self.u_max);
            let n = self.n;
            for i in 0..n {
                let ax: f64 = self.a[i * n..(i + 1) * n]
                    .iter()
                    .zip(&self.x)
                    .map(|(a, x)| a * x)
                    .sum();
                self.x_next[i] = ax + self.b[i] * e;
            }
            std::mem::swap(&mut self.x, &mut self.x_next);
            u
        }

        pub fn reset(&mut self) {
            self.x.iter_mut().for_each(|v| *v = 0.0);
        }

        pub fn state(&self) -> &[f64] {
            &self.x
        }

        pub fn set_state(&mut self, x: &[f64]) -> Result<(), String> {
            if x.len() != self.n {
                return Err(format!(
                    "controller state has {} entries, got {}",
                    self.n,
                    x.len()
                ));
            }
            self.x.copy_from_slice(x);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::resources::parse;

    fn spec(u_max: f64) -> ModelSpec {
        // x+ = 0.5 x + e, u = 2 x + 0.5 e
        parse(&format!(
            "quadfmu 1\nkind controller\nguid g\ndt 0.001\nstates 1\ninputs 1\na 0.5\nb 1\nc 2\nd 0.5\n\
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
        m.tick(); // x = 0.75
        assert_eq!(m.output(), 2.0 * 0.75 + 0.375);
        m.tick(); // x = 0.375 + 0.75
        assert_eq!(m.state(), vec![1.125]);
    }

    #[test]
    fn clamps_and_resets() {
        let mut m = ControllerModel::new(&spec(1.0)).unwrap();
        m.set_input(0, 10.0);
        assert_eq!(m.output(), 1.0);
        m.tick();
        m.reset();
        assert_eq!((m.state(), m.input(0), m.output()), (vec![0.0], 0.0, 0.0));
        assert!(m.set_state(&[]).is_err());
    }
}
