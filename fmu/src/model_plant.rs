//! The plant FMU: inputs `command` and `disturbance` (the exporter's B adds the disturbance at the plant input or
//! output), output `angle`. A continuous plant (x' = A x + B u) is integrated exactly over each communication
//! step with the inputs held: the zero-order-hold discretisation for that step length, computed on first use and
//! cached. A discrete plant (x+ = A x + B u) is ticked by the instance like the controller.

use crate::model::Model;
use crate::resources::ModelSpec;
use nalgebra::DMatrix;
use quadcore::lti::{zoh_matrices, TimeBase};

/// Step lengths whose discretisation is kept: a fixed-step master needs one, plus one for a shortened last step;
/// masters that vary the step recompute (one small matrix exponential each).
const CACHE_SIZE: usize = 8;

pub struct PlantModel {
    n: usize,
    timing: TimeBase,
    /// Row-major n x n and n x 2: the discrete matrices (sampled) or the continuous ones.
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: [f64; 2],
    /// Continuous plants: (h bits, Phi(h), Gamma(h)), most recent last.
    cache: Vec<(u64, Vec<f64>, Vec<f64>)>,
    x: Vec<f64>,
    x_next: Vec<f64>,
    u: [f64; 2],
}

impl PlantModel {
    pub fn new(spec: &ModelSpec) -> Result<PlantModel, String> {
        let (sys, n) = (&spec.model, spec.model.order());
        if sys.inputs() != 2 || sys.outputs() != 1 {
            return Err(format!(
                "a plant needs 2 inputs (command, disturbance) and one output, got {} x {}",
                sys.outputs(),
                sys.inputs()
            ));
        }
        Ok(PlantModel {
            n,
            timing: sys.time(),
            a: sys.a_row_major(),
            b: sys.b().transpose().as_slice().to_vec(),
            c: sys.c_row(),
            d: [sys.d()[(0, 0)], sys.d()[(0, 1)]],
            cache: Vec::new(),
            x: vec![0.0; n],
            x_next: vec![0.0; n],
            u: [0.0; 2],
        })
    }

    /// Index into `cache` of the exact discretisation over `h` seconds, computing it if absent.
    fn discretisation(&mut self, h: f64) -> Result<usize, String> {
        let key = h.to_bits();
        if let Some(i) = self.cache.iter().position(|(k, _, _)| *k == key) {
            return Ok(i);
        }
        let n = self.n;
        let a = DMatrix::from_row_slice(n, n, &self.a);
        let b = DMatrix::from_row_slice(n, 2, &self.b);
        let (phi, gamma) = zoh_matrices(&a, &b, h)
            .map_err(|err| format!("cannot discretise the plant over {h} s: {err}"))?;
        // row-major, the layout `update` reads
        let phi: Vec<f64> = phi.transpose().iter().copied().collect();
        let gamma: Vec<f64> = gamma.transpose().iter().copied().collect();
        if phi.iter().chain(&gamma).any(|v| !v.is_finite()) {
            return Err(format!(
                "the plant's discretisation over {h} s overflows (an unstable plant over too long a step)"
            ));
        }
        if self.cache.len() == CACHE_SIZE {
            self.cache.remove(0);
        }
        self.cache.push((key, phi, gamma));
        Ok(self.cache.len() - 1)
    }

    /// x <- a x + b u.
    fn update(n: usize, a: &[f64], b: &[f64], x: &[f64], u: [f64; 2], out: &mut [f64]) {
        for i in 0..n {
            let ax: f64 = a[i * n..(i + 1) * n]
                .iter()
                .zip(x)
                .map(|(a, x)| a * x)
                .sum();
            out[i] = ax + b[2 * i] * u[0] + b[2 * i + 1] * u[1];
        }
    }
}

impl Model for PlantModel {
    fn variable_names(&self) -> &'static [&'static str] {
        &["command", "disturbance", "angle"]
    }

    fn input(&self, i: usize) -> f64 {
        self.u[i]
    }

    fn set_input(&mut self, i: usize, value: f64) {
        self.u[i] = value;
    }

    fn output(&mut self) -> f64 {
        let cx: f64 = self.c.iter().zip(&self.x).map(|(c, x)| c * x).sum();
        cx + self.d[0] * self.u[0] + self.d[1] * self.u[1]
    }

    fn timing(&self) -> TimeBase {
        self.timing
    }

    fn advance(&mut self, h: f64) -> Result<(), String> {
        match self.timing {
            TimeBase::Discrete(_) => {
                Self::update(self.n, &self.a, &self.b, &self.x, self.u, &mut self.x_next)
            }
            TimeBase::Continuous => {
                let i = self.discretisation(h)?;
                let (_, phi, gamma) = &self.cache[i];
                Self::update(self.n, phi, gamma, &self.x, self.u, &mut self.x_next);
            }
        }
        std::mem::swap(&mut self.x, &mut self.x_next);
        Ok(())
    }

    fn reset(&mut self) {
        self.x.iter_mut().for_each(|v| *v = 0.0);
        self.u = [0.0; 2];
    }

    fn state(&self) -> Vec<f64> {
        self.x.clone()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), String> {
        if state.len() != self.n {
            return Err(format!(
                "plant state has {} entries, got {}",
                self.n,
                state.len()
            ));
        }
        self.x.copy_from_slice(state);
        Ok(())
    }

    fn state_len(&self) -> usize {
        self.n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::resources::parse;

    /// The first-order plant of `model.txt` lines `abc` (no feedthrough) on time base `time`.
    fn first_order(time: &str, abc: &str) -> PlantModel {
        let text = format!(
            "quadfmu 2\nkind plant\nguid g\ntime {time}\nstates 1\ninputs 2\n{abc}\nd 0 0\n"
        );
        PlantModel::new(&parse(&text).unwrap()).unwrap()
    }

    #[test]
    fn steps_a_first_order_plant() {
        // x+ = 0.5 x + u + 2 d, y = 3 x
        let mut p = first_order("discrete\ndt 0.001", "a 0.5\nb 1 2\nc 3");
        p.set_input(0, 1.0);
        p.set_input(1, 0.25);
        assert_eq!(p.output(), 0.0);
        p.advance(1e-3).unwrap();
        assert_eq!(p.output(), 3.0 * 1.5);
        p.advance(1e-3).unwrap();
        assert_eq!(p.output(), 3.0 * (0.75 + 1.5));
        let s = p.state();
        p.reset();
        assert_eq!((p.output(), p.input(0)), (0.0, 0.0));
        p.set_state(&s).unwrap();
        assert_eq!(p.output(), 3.0 * 2.25);
        assert!(p.set_state(&[1.0, 2.0]).is_err());
    }

    #[test]
    fn integrates_a_continuous_plant_exactly_over_any_step() {
        // x' = -2 x + u + 3 d, y = x: x(h) = e^{-2h} x0 + (1 - e^{-2h}) / 2 (u + 3 d)
        let mut p = first_order("continuous", "a -2\nb 1 3\nc 1");
        p.set_input(0, 1.0);
        p.set_input(1, 0.5);
        let mut x = 0.0f64;
        for h in [1e-3, 0.25, 1.5e-3, 1e-3, 0.0105, 0.25] {
            p.advance(h).unwrap();
            x = (-2.0 * h).exp() * x + (1.0 - (-2.0 * h).exp()) / 2.0 * 2.5;
            assert!((p.output() - x).abs() < 1e-14, "h = {h}");
        }
        assert_eq!(p.cache.len(), 4); // each distinct step length discretised once
        for k in 0..2 * CACHE_SIZE {
            p.advance(1e-3 * (k + 2) as f64).unwrap();
        }
        assert_eq!(p.cache.len(), CACHE_SIZE);
    }

    #[test]
    fn an_overflowing_discretisation_is_an_error() {
        let mut p = first_order("continuous", "a 50\nb 1 1\nc 1");
        assert!(p.advance(1e-3).is_ok());
        assert!(p.advance(1e3).unwrap_err().contains("overflows"));
    }
}
