//! `hinfnorm(sys, dt, tol) -> (norm, omega, stable)`: the H-inf norm of a state-space model.

use pyo3::prelude::*;
use quadcore::analysis::hinfnorm::hinfnorm as core_hinfnorm;

use crate::conversion::ModelArg;
use crate::errors::to_py;

/// H-inf norm of the model `sys` = (A, B, C, D), continuous (`dt` None) or discrete with sample time `dt` (s).
/// Returns (norm, peak frequency in rad/s, stable). Relative accuracy `tol`.
#[pyfunction]
#[pyo3(signature = (sys, dt=None, tol=1e-10))]
fn hinfnorm(
    py: Python<'_>,
    sys: ModelArg,
    dt: Option<f64>,
    tol: f64,
) -> PyResult<(f64, f64, bool)> {
    let sys = sys.model("sys", dt)?;
    let r = py
        .allow_threads(|| core_hinfnorm(&sys, tol))
        .map_err(to_py)?;
    Ok((r.norm, r.omega, r.stable))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(hinfnorm, m)?)
}
