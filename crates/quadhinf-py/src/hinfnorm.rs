//! `hinfnorm(a, b, c, d, dt, tol) -> (norm, omega, stable)`: the H-inf norm of a state-space model.

use nalgebra::DMatrix;
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use quadcore::analysis::hinfnorm::hinfnorm as core_hinfnorm;
use quadcore::lti::{StateSpace, TimeBase};

use crate::errors::to_py;

fn to_dmatrix(name: &str, m: &PyReadonlyArray2<f64>) -> PyResult<DMatrix<f64>> {
    let v = m.as_array();
    let (r, c) = v.dim();
    if v.iter().any(|x| !x.is_finite()) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{name} has a non-finite entry"
        )));
    }
    Ok(DMatrix::from_fn(r, c, |i, j| v[[i, j]]))
}

/// H-inf norm of x' = A x + B u, y = C x + D u (`dt` None) or its discrete analogue with sample time `dt` (s).
/// Returns (norm, peak frequency in rad/s, stable). Relative accuracy `tol`.
#[pyfunction]
#[pyo3(signature = (a, b, c, d, dt=None, tol=1e-10))]
#[allow(clippy::too_many_arguments)]
fn hinfnorm(
    py: Python<'_>,
    a: PyReadonlyArray2<f64>,
    b: PyReadonlyArray2<f64>,
    c: PyReadonlyArray2<f64>,
    d: PyReadonlyArray2<f64>,
    dt: Option<f64>,
    tol: f64,
) -> PyResult<(f64, f64, bool)> {
    let sys = StateSpace::new(
        to_dmatrix("A", &a)?,
        to_dmatrix("B", &b)?,
        to_dmatrix("C", &c)?,
        to_dmatrix("D", &d)?,
        TimeBase::new(dt).map_err(to_py)?,
    )
    .map_err(to_py)?;
    let r = py
        .allow_threads(|| core_hinfnorm(&sys, tol))
        .map_err(to_py)?;
    Ok((r.norm, r.omega, r.stable))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(hinfnorm, m)?)
}
