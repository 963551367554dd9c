//! Binding of the discrete controller runtime (`quadcore::runtime`) and the embedded C export.

use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use quadcore::runtime::{c_export, Controller, Controller32};

use crate::conversion::{ModelArg, Wrap};
use crate::errors::to_py;

/// The controller in either precision.
#[derive(Clone)]
enum Inner {
    F64(Controller),
    F32(Controller32),
}

/// A discrete controller u = K (r - y) (cascade of sections, see quadcore::runtime).
#[pyclass(name = "RuntimeController", module = "quadhinf._core")]
#[derive(Clone)]
pub struct PyController {
    inner: Inner,
    base: Controller,
}

/// The error for a non-finite controller output or state (`at`: by which step of a `run`).
fn diverged(at: Option<usize>) -> PyErr {
    let when = at.map_or(String::new(), |i| format!(" by step {i}"));
    PyValueError::new_err(format!(
        "the controller output or state became non-finite{when}: the controller is unstable or \
         overflowed (check K's poles, its scaling, and the precision)"
    ))
}

impl PyController {
    /// The f64 controller (the Monte-Carlo runs use it).
    pub fn base(&self) -> &Controller {
        &self.base
    }
}

#[pymethods]
impl PyController {
    /// From a discrete SISO model `k` = (A, B, C, D) with sample time `dt` (s) and output limits.
    #[new]
    #[pyo3(signature = (k, dt, u_min, u_max, precision = "f64"))]
    fn new(k: ModelArg, dt: f64, u_min: f64, u_max: f64, precision: &str) -> PyResult<Self> {
        let base = Controller::from_model(&k.siso("K", Some(dt))?, u_min, u_max).map_err(to_py)?;
        let inner = match precision {
            "f64" => Inner::F64(base.clone()),
            "f32" => Inner::F32(base.try_cast().map_err(to_py)?),
            other => {
                return Err(PyValueError::new_err(format!(
                    "precision must be 'f32' or 'f64', got {other:?}"
                )))
            }
        };
        Ok(Self { inner, base })
    }

    /// One step: returns u for reference r and measurement y; an error once the output is not finite (an
    /// unstable controller diverging, or an overflow), never a NaN command.
    fn step(&mut self, r: f64, y: f64) -> PyResult<f64> {
        let (u, ok) = match &mut self.inner {
            Inner::F64(k) => (k.step(r, y), k.state_is_finite()),
            Inner::F32(k) => (k.step(r as f32, y as f32) as f64, k.state_is_finite()),
        };
        if u.is_finite() && ok {
            Ok(u)
        } else {
            Err(diverged(None))
        }
    }

    /// Steps over whole arrays (the GIL released); returns u as float64.
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        reference: Wrap<Vec<f64>>,
        measurement: Wrap<Vec<f64>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (r, y) = (&reference[..], &measurement[..]);
        if r.len() != y.len() {
            return Err(PyValueError::new_err(format!(
                "reference ({}) and measurement ({}) must have the same length",
                r.len(),
                y.len()
            )));
        }
        let inner = &mut self.inner;
        let out = py.allow_threads(|| -> quadcore::Result<Vec<f64>> {
            let mut out = vec![0.0; r.len()];
            match inner {
                Inner::F64(k) => k.run(r, y, &mut out)?,
                Inner::F32(k) => {
                    for ((o, &ri), &yi) in out.iter_mut().zip(r).zip(y) {
                        *o = k.step(ri as f32, yi as f32) as f64;
                    }
                }
            }
            Ok(out)
        });
        let out = out.map_err(to_py)?;
        if let Some(i) = out.iter().position(|u| !u.is_finite()) {
            return Err(diverged(Some(i)));
        }
        let ok = match &self.inner {
            Inner::F64(k) => k.state_is_finite(),
            Inner::F32(k) => k.state_is_finite(),
        };
        if !ok {
            return Err(diverged(Some(out.len())));
        }
        Ok(out.into_pyarray(py))
    }

    fn reset(&mut self) {
        match &mut self.inner {
            Inner::F64(k) => k.reset(),
            Inner::F32(k) => k.reset(),
        }
    }

    /// The state vector (length `order`).
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        match &self.inner {
            Inner::F64(k) => k.state(),
            Inner::F32(k) => k.state(),
        }
        .into_pyarray(py)
    }

    fn set_state(&mut self, state: Wrap<Vec<f64>>) -> PyResult<()> {
        match &mut self.inner {
            Inner::F64(k) => k.set_state(&state),
            Inner::F32(k) => k.set_state(&state),
        }
        .map_err(to_py)
    }

    #[getter]
    fn order(&self) -> usize {
        self.base.order()
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.base.dt()
    }

    #[getter]
    fn limits(&self) -> (f64, f64) {
        self.base.limits()
    }

    #[getter]
    fn precision(&self) -> &'static str {
        match self.inner {
            Inner::F64(_) => "f64",
            Inner::F32(_) => "f32",
        }
    }

    #[getter]
    fn n_sections(&self) -> usize {
        self.base.coeffs().len()
    }

    /// The f64 design: (input gain, [(order, f = A - I row-major 2x2, g, h, d), ...]) in cascade order.
    #[allow(clippy::type_complexity)]
    fn sections(&self) -> (f64, Vec<(usize, [f64; 4], [f64; 2], [f64; 2], f64)>) {
        let secs = self
            .base
            .coeffs()
            .iter()
            .map(|c| (c.order, c.f, c.g, c.h, c.d))
            .collect();
        (self.base.gain(), secs)
    }

    /// State-space matrices (a row-major, b, c, d) of the realised cascade (f64 design).
    fn to_state_space(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>, f64) {
        self.base.to_state_space()
    }

    /// C99 header and source text for `precision` ("f32" or "f64"), functions prefixed by `name`.
    fn c_code(&self, name: &str, precision: &str) -> PyResult<(String, String)> {
        let code = match precision {
            "f64" => c_export::generate(&self.base, name),
            "f32" => c_export::generate(&self.base.try_cast::<f32>().map_err(to_py)?, name),
            other => {
                return Err(PyValueError::new_err(format!(
                    "precision must be 'f32' or 'f64', got {other:?}"
                )))
            }
        }
        .map_err(to_py)?;
        Ok((code.header, code.source))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyController>()?;
    Ok(())
}
