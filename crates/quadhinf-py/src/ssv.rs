//! Mixed real/complex structured singular value bounds (`quadcore::analysis::ssv`).

use crate::conversion::{LoopArg, Wrap};
use crate::errors::to_py;
use nalgebra::DMatrix;
use numpy::{Complex64, PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use quadcore::analysis::mu as core_mu;
use quadcore::analysis::ssv::{self as core_ssv, Block, BlockKind, Structure};

fn to_structure(blocks: &[(String, usize)]) -> PyResult<Structure> {
    let parsed: PyResult<Vec<Block>> = blocks
        .iter()
        .enumerate()
        .map(|(i, (kind, size))| {
            let kind = match kind.as_str() {
                "real" => BlockKind::Real,
                "complex" => BlockKind::Full,
                "repeated_complex" => BlockKind::RepeatedComplex,
                other => {
                    return Err(PyValueError::new_err(format!(
                        "blocks[{i}]: kind must be 'real', 'complex' or 'repeated_complex', got {other:?}"
                    )))
                }
            };
            Ok(Block { kind, size: *size })
        })
        .collect();
    Structure::new(&parsed?).map_err(to_py)
}

fn stack_to_py<'py>(
    py: Python<'py>,
    mats: Vec<&DMatrix<Complex64>>,
    n: usize,
) -> PyResult<Bound<'py, PyArray3<Complex64>>> {
    let mut flat = Vec::with_capacity(mats.len() * n * n);
    for m in &mats {
        for i in 0..n {
            for j in 0..n {
                flat.push(m[(i, j)]);
            }
        }
    }
    PyArray1::from_vec(py, flat).reshape([mats.len(), n, n])
}

/// Mixed-mu bounds of a stack `m` (n_freq, n, n) complex for `blocks`, a list of `(kind, size)` with kind
/// 'real' (repeated real scalar), 'complex' (full complex block) or 'repeated_complex'.
/// Returns a dict: `upper`, `lower` (n_freq,), `delta`, `d`, `g` (n_freq, n, n).
#[pyfunction]
fn ssv<'py>(
    py: Python<'py>,
    m: PyReadonlyArray3<'py, Complex64>,
    blocks: Vec<(String, usize)>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = to_structure(&blocks)?;
    let a = m.as_array();
    let (nf, r, c) = a.dim();
    if r != c || r != s.dim() {
        return Err(PyValueError::new_err(format!(
            "M must have shape (n_freq, {n}, {n}) for blocks of total size {n}, got ({nf}, {r}, {c})",
            n = s.dim()
        )));
    }
    let mats: Vec<DMatrix<Complex64>> = (0..nf)
        .map(|k| DMatrix::from_fn(r, c, |i, j| a[[k, i, j]]))
        .collect();
    let pts = py
        .allow_threads(|| core_ssv::ssv(&mats, &s))
        .map_err(to_py)?;
    let out = PyDict::new(py);
    let n = s.dim();
    out.set_item(
        "upper",
        PyArray1::from_vec(py, pts.iter().map(|p| p.upper).collect()),
    )?;
    out.set_item(
        "lower",
        PyArray1::from_vec(py, pts.iter().map(|p| p.lower).collect()),
    )?;
    out.set_item(
        "delta",
        stack_to_py(py, pts.iter().map(|p| &p.delta).collect(), n)?,
    )?;
    out.set_item("d", stack_to_py(py, pts.iter().map(|p| &p.d).collect(), n)?)?;
    out.set_item("g", stack_to_py(py, pts.iter().map(|p| &p.g).collect(), n)?)?;
    Ok(out)
}

/// Loop matrices (n_freq, 4, 4) of the SISO loop with a real gain `(1 + spread delta_r)` beside the complex cover
/// `W`, the loop `models` as for `mu_loop` (one time base, `dt`), `omega` in rad/s; see
/// `quadcore::analysis::mu::mixed_loop_matrices`.
#[pyfunction]
#[pyo3(signature = (models, omega, spread, dt=None))]
fn mixed_loop_matrices<'py>(
    py: Python<'py>,
    models: LoopArg,
    omega: Wrap<Vec<f64>>,
    spread: f64,
    dt: Option<f64>,
) -> PyResult<Bound<'py, PyArray3<Complex64>>> {
    let lp = models.uncertain_loop(dt)?;
    let ms = py
        .allow_threads(|| core_mu::mixed_loop_matrices(&lp, &omega, spread))
        .map_err(to_py)?;
    stack_to_py(py, ms.iter().collect(), 4)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(ssv, m)?)?;
    m.add_function(wrap_pyfunction!(mixed_loop_matrices, m)?)?;
    Ok(())
}
