//! Structured singular value of the SISO uncertain loop (`quadcore::analysis::mu`).

use crate::conversion::{array, dict_of, LoopArg, ModelArg, Wrap};
use crate::errors::to_py;
use numpy::{Complex64, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use quadcore::analysis::mu;

/// mu curves of the uncertain loop `models` (the dict of model tuples `(A, B, C, D)` with keys G, K, W, Ws, Wu)
/// on `omega` (rad/s); `dt` for discrete-time models (all on one sample time).
/// Returns a dict of arrays: `robust_stability`, `rp_upper`, `rp_lower`, `d_scale`, `nominal_performance`.
#[pyfunction]
#[pyo3(signature = (models, omega, dt=None))]
fn mu_loop<'py>(
    py: Python<'py>,
    models: LoopArg,
    omega: Wrap<Vec<f64>>,
    dt: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let lp = models.uncertain_loop(dt)?;
    let r = py
        .allow_threads(|| mu::mu_loop(&lp, &omega))
        .map_err(to_py)?;
    Ok(dict_of!(py, r, {
        robust_stability => array, rp_upper => array, rp_lower => array, d_scale => array,
        nominal_performance => array
    }))
}

/// Closed-loop poles of `u = K (r - y)`, `y = G u`, as a complex array.
#[pyfunction]
fn closed_loop_poles<'py>(
    py: Python<'py>,
    g: ModelArg,
    k: ModelArg,
) -> PyResult<Bound<'py, PyArray1<Complex64>>> {
    let (gs, ks) = (g.siso("G", None)?, k.siso("K", None)?);
    let p = py
        .allow_threads(|| mu::closed_loop_poles(&gs, &ks))
        .map_err(to_py)?;
    Ok(PyArray1::from_vec(py, p))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(mu_loop, m)?)?;
    m.add_function(wrap_pyfunction!(closed_loop_poles, m)?)?;
    Ok(())
}
