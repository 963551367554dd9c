//! The one place Python values become core values (in the style of polars' `conversion` module): `Wrap<T>` carries
//! a core type through pyo3's `FromPyObject`, so a binding function declares what it takes (`Wrap<Vec<f64>>`,
//! `Wrap<Hold>`, a [`ModelArg`]) and none marshals by hand. A wrong type is a `TypeError` naming the argument
//! (pyo3 adds the name); a wrong value a `ValueError` (via `errors::to_py`).
//!
//! Records go back the other way as dicts built by [`dict_of!`]: one item per field, keyed by the field's name, so
//! the keys of a `_core.pyi` schema are the core's field names.
//!
//! A model crosses one way everywhere: the tuple `(A, B, C, D)` of float64 arrays that `quadhinf._lti` builds,
//! A (n, n); B (n,) or (n, m); C (n,) or (p, n); D a number or (p, m). Its time base is a separate `dt` argument
//! (None: continuous).

use nalgebra::DMatrix;
use numpy::{Complex64, Element, IntoPyArray, PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use quadcore::analysis::mu::UncertainLoop;
use quadcore::ident::Hold;
use quadcore::lti::{StateSpace, TimeBase};
use quadcore::sim::monte_carlo::Scenario;
use quadcore::sim::Axis;
use quadcore::QuadError;

use crate::errors::to_py;

/// A dict with one item per listed field of a record, keyed by the field's name: `field` converts the value by
/// pyo3's `IntoPyObject`, `field => f` by `f(py, value)` (e.g. [`array`]). Evaluates to the `Bound<PyDict>`; a
/// conversion error returns from the enclosing function.
macro_rules! dict_of {
    ($py:expr, $record:expr, { $($field:ident $(=> $conv:expr)?),* $(,)? }) => {{
        let record = $record;
        let dict = pyo3::types::PyDict::new($py);
        $(
            pyo3::types::PyDictMethods::set_item(
                &dict,
                stringify!($field),
                dict_of!(@value $py, record.$field $(, $conv)?),
            )?;
        )*
        dict
    }};
    (@value $py:expr, $v:expr) => { $v };
    (@value $py:expr, $v:expr, $conv:expr) => { $conv($py, $v) };
}
pub(crate) use dict_of;

/// A vector as a 1-D numpy array (no copy).
pub fn array<T: Element>(py: Python<'_>, v: Vec<T>) -> Bound<'_, PyArray1<T>> {
    v.into_pyarray(py)
}

/// A core value extracted from a Python object; derefs to the value.
pub struct Wrap<T>(pub T);

impl<T> std::ops::Deref for Wrap<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

/// A 1-D float64 array (or any sequence of numbers) as a vector.
impl<'py> FromPyObject<'py> for Wrap<Vec<f64>> {
    fn extract_bound(ob: &Bound<'py, PyAny>) -> PyResult<Self> {
        if let Ok(a) = ob.extract::<PyReadonlyArray1<'py, f64>>() {
            return Ok(Wrap(a.as_array().iter().copied().collect()));
        }
        ob.extract::<Vec<f64>>().map(Wrap).map_err(|_| {
            PyTypeError::new_err(format!(
                "expected a 1-D float64 array, got {}",
                type_name(ob)
            ))
        })
    }
}

/// A 2-D float64 array as a matrix (numpy's logical row-major order is kept).
impl<'py> FromPyObject<'py> for Wrap<DMatrix<f64>> {
    fn extract_bound(ob: &Bound<'py, PyAny>) -> PyResult<Self> {
        let a = ob.extract::<PyReadonlyArray2<'py, f64>>().map_err(|_| {
            PyTypeError::new_err(format!(
                "expected a 2-D float64 array, got {}",
                type_name(ob)
            ))
        })?;
        let v = a.as_array();
        let (r, c) = v.dim();
        Ok(Wrap(DMatrix::from_fn(r, c, |i, j| v[[i, j]])))
    }
}

/// The input hold of a simulation: "zoh" or "foh".
impl<'py> FromPyObject<'py> for Wrap<Hold> {
    fn extract_bound(ob: &Bound<'py, PyAny>) -> PyResult<Self> {
        match ob.extract::<String>()?.as_str() {
            "zoh" => Ok(Wrap(Hold::Zoh)),
            "foh" => Ok(Wrap(Hold::Foh)),
            other => Err(PyValueError::new_err(format!(
                "hold must be 'zoh' or 'foh', got {other:?}"
            ))),
        }
    }
}

/// An attitude axis by name ("roll", "pitch").
impl<'py> FromPyObject<'py> for Wrap<Axis> {
    fn extract_bound(ob: &Bound<'py, PyAny>) -> PyResult<Self> {
        Axis::parse(&ob.extract::<String>()?)
            .map(Wrap)
            .map_err(to_py)
    }
}

/// The matrices `(A, B, C, D)` of a model as passed from Python; [`ModelArg::model`] validates them.
pub struct ModelArg {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
}

impl<'py> FromPyObject<'py> for ModelArg {
    fn extract_bound(ob: &Bound<'py, PyAny>) -> PyResult<Self> {
        let (a, b, c, d): (
            Bound<'py, PyAny>,
            Bound<'py, PyAny>,
            Bound<'py, PyAny>,
            Bound<'py, PyAny>,
        ) = ob.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "expected a model tuple (A, B, C, D) of float64 arrays, got {}",
                type_name(ob)
            ))
        })?;
        let Wrap(a) = a.extract::<Wrap<DMatrix<f64>>>()?;
        // a SISO model's B and C may come as 1-D arrays: B a column, C a row
        let b = match b.extract::<Wrap<Vec<f64>>>() {
            Ok(Wrap(v)) => DMatrix::from_column_slice(v.len(), 1, &v),
            Err(_) => b.extract::<Wrap<DMatrix<f64>>>()?.0,
        };
        let c = match c.extract::<Wrap<Vec<f64>>>() {
            Ok(Wrap(v)) => DMatrix::from_row_slice(1, v.len(), &v),
            Err(_) => c.extract::<Wrap<DMatrix<f64>>>()?.0,
        };
        let d = match d.extract::<f64>() {
            Ok(v) => DMatrix::from_element(1, 1, v),
            Err(_) => d.extract::<Wrap<DMatrix<f64>>>()?.0,
        };
        Ok(ModelArg { a, b, c, d })
    }
}

impl ModelArg {
    /// The validated model on time base `dt` (None: continuous); error messages start with `name`.
    pub fn model(self, name: &str, dt: Option<f64>) -> PyResult<StateSpace> {
        let time = TimeBase::new(dt).map_err(to_py)?;
        StateSpace::new(self.a, self.b, self.c, self.d, time).map_err(|e| to_py(named(name, e)))
    }

    /// As [`ModelArg::model`], and it must have one input and one output.
    pub fn siso(self, name: &str, dt: Option<f64>) -> PyResult<StateSpace> {
        let m = self.model(name, dt)?;
        m.require_siso(name).map_err(to_py)?;
        Ok(m)
    }
}

/// The five models of the SISO uncertain loop as the dict `{"G": .., "K": .., "W": .., "Ws": .., "Wu": ..}` of
/// model tuples that `quadhinf.analysis.mu` builds; [`LoopArg::uncertain_loop`] validates them.
#[derive(FromPyObject)]
pub struct LoopArg {
    #[pyo3(item("G"))]
    g: ModelArg,
    #[pyo3(item("K"))]
    k: ModelArg,
    #[pyo3(item("W"))]
    w: ModelArg,
    #[pyo3(item("Ws"))]
    ws: ModelArg,
    #[pyo3(item("Wu"))]
    wu: ModelArg,
}

impl LoopArg {
    /// The loop on time base `dt` (None: continuous).
    pub fn uncertain_loop(self, dt: Option<f64>) -> PyResult<UncertainLoop> {
        UncertainLoop::new(
            self.g.siso("G", dt)?,
            self.k.siso("K", dt)?,
            self.w.siso("W", dt)?,
            self.ws.siso("Ws", dt)?,
            self.wu.siso("Wu", dt)?,
        )
        .map_err(to_py)
    }
}

/// The settings both kinds of Monte-Carlo run share, as the dict `quadhinf.sim.monte_carlo._run_settings` builds
/// (extra keys are ignored): `horizon`, `dt` (s), `disturbance` from `disturbance_time` (s; None: horizon / 2),
/// `noise`, `seed`, `u_limits` (None: unlimited) and `keep`, the number of leading runs whose traces are kept.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct RunSettings {
    horizon: f64,
    dt: f64,
    disturbance: f64,
    disturbance_time: Option<f64>,
    noise: f64,
    seed: u64,
    u_limits: Option<(f64, f64)>,
    pub keep: i64,
}

impl RunSettings {
    /// The scenario of these settings with a reference step of `step`.
    pub fn scenario(&self, step: f64) -> Scenario {
        Scenario {
            horizon: self.horizon,
            dt: self.dt,
            step,
            disturbance: self.disturbance,
            disturbance_time: self.disturbance_time,
            noise: self.noise,
            seed: self.seed,
            u_limits: self.u_limits,
            ..Default::default()
        }
    }
}

/// The error with `name: ` before an invalid-input message (the argument it came from).
fn named(name: &str, e: QuadError) -> QuadError {
    match e {
        QuadError::InvalidInput(m) => QuadError::InvalidInput(format!("{name}: {m}")),
        other => other,
    }
}

/// A complex response from its real and imaginary parts (of one length).
pub fn complex_from_parts(re: &[f64], im: &[f64]) -> PyResult<Vec<Complex64>> {
    if re.len() != im.len() {
        return Err(PyValueError::new_err(format!(
            "response real and imaginary parts differ in length ({} vs {})",
            re.len(),
            im.len()
        )));
    }
    Ok(re
        .iter()
        .zip(im)
        .map(|(a, b)| Complex64::new(*a, *b))
        .collect())
}

fn type_name(ob: &Bound<'_, PyAny>) -> String {
    ob.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "an unknown type".into())
}
