//! The plant FMU: an LTI plant already discretised exactly (zero-order hold at the tick) on the Python side,
//! inputs `command` and `disturbance` (added to the command at the plant input by the exporter's B), output `angle`.

use crate::model::Model;
use crate::resources::ModelSpec;

pub struct PlantModel {
    n: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: [f64; 2],
    x: Vec<f64>,
    x_next: Vec<f64>,
    u: [f64; 2],
}

impl PlantModel {
    pub fn new(spec: &ModelSpec) -> Result<PlantModel, String> {
        if spec.m != 2 || spec.d.len() != 2 {
            return Err(format!(
                "a plant needs 2 inputs (command, disturbance), got {}",
                spec.m
            ));
        }
        Ok(PlantModel {
            n: spec.n,
            a: spec.a.clone(),
            b: spec.b.clone(),
            c: spec.c.clone(),
            d: [spec.d[0], spec.d[1]],
            x: vec![0.0; spec.n],
            x_next: vec![0.0; spec.n],
            u: [0.0; 2],
        })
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

    fn tick(&mut self) {
        let n = self.n;
        for i in 0..n {
            let row = &self.a[i * n..(i + 1) * n];
            let ax: f64 = row.iter().zip(&self.x).map(|(a, x)| a * x).sum();
            self.x_next[i] = ax + self.b[2 * i] * self.u[0] + self.b[2 * i + 1] * self.u[1];
        }
        std::mem::swap(&mut self.x, &mut self.x_next);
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

    #[test]
    fn steps_a_first_order_plant() {
        // x+ = 0.5 x + u + 2 d, y = 3 x
        let spec = parse("quadfmu 1\nkind plant\nguid g\ndt 0.001\nstates 1\ninputs 2\na 0.5\nb 1 2\nc 3\nd 0 0\n")
            .unwrap();
        let mut p = PlantModel::new(&spec).unwrap();
        p.set_input(0, 1.0);
        p.set_input(1, 0.25);
        assert_eq!(p.output(), 0.0);
        p.tick();
        assert_eq!(p.output(), 3.0 * 1.5);
        p.tick();
        assert_eq!(p.output(), 3.0 * (0.75 + 1.5));
        let s = p.state();
        p.reset();
        assert_eq!((p.output(), p.input(0)), (0.0, 0.0));
        p.set_state(&s).unwrap();
        assert_eq!(p.output(), 3.0 * 2.25);
        assert!(p.set_state(&[1.0, 2.0]).is_err());
    }
}
