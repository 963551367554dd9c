//! `HinfStructProblem`: fixed-structure H-inf tuning (`quadcore::design::hinfstruct`) of a tunable block
//! on a list of generalized plants. Built once (the plants' responses on their grids are computed then);
//! `evaluate(theta)` and `solve(x0, starts, ...)` release the GIL.

use nalgebra::DMatrix;
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use quadcore::design::hinfstruct::{
    GenPlant, LoopConstraint, LoopKind, PlantGrid, Problem, SolveOptions,
};
use quadcore::design::nonsmooth::{BfgsOptions, Bounds};
use quadcore::design::tunable::{Tape, TunableSs};

use crate::conversion::dict_of;
use crate::errors::to_py;

/// A generalized plant as passed from Python: `(A, B, C, D, nw, ny, dt)`.
type PlantArg<'py> = (
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    usize,
    usize,
    Option<f64>,
);

fn dmatrix(m: &PyReadonlyArray2<'_, f64>) -> DMatrix<f64> {
    let v = m.as_array();
    let (r, c) = v.dim();
    DMatrix::from_fn(r, c, |i, j| v[[i, j]])
}

fn entries(name: &str, e: &PyReadonlyArray1<'_, i64>) -> PyResult<Vec<Option<usize>>> {
    e.as_array()
        .iter()
        .map(|&v| match v {
            -1 => Ok(None),
            v if v >= 0 => Ok(Some(v as usize)),
            v => Err(PyValueError::new_err(format!(
                "structure: {name} entry {v} is neither a tape node nor -1 (zero)"
            ))),
        })
        .collect()
}

#[pyclass(module = "quadhinf._core")]
pub struct HinfStructProblem {
    problem: Problem,
}

#[pymethods]
impl HinfStructProblem {
    /// `plants`: list of `(A, B, C, D, nw, ny, dt)`; the tape `(code, a, b, value)` over `len(names)`
    /// parameters; the block's `(nk, ny, nu)` and entry arrays (tape node or -1) of A, B, C, D in row-major
    /// order; `lower`/`upper` bounds; `per_decade` grid density (or explicit `omega`, rad/s).
    #[new]
    #[pyo3(signature = (plants, code, a, b, value, names, shape, ea, eb, ec, ed, lower, upper, per_decade=40, omega=None, constraints=Vec::new(), penalty=10.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        plants: Vec<PlantArg<'_>>,
        code: PyReadonlyArray1<'_, i64>,
        a: PyReadonlyArray1<'_, i64>,
        b: PyReadonlyArray1<'_, i64>,
        value: PyReadonlyArray1<'_, f64>,
        names: Vec<String>,
        shape: (usize, usize, usize),
        ea: PyReadonlyArray1<'_, i64>,
        eb: PyReadonlyArray1<'_, i64>,
        ec: PyReadonlyArray1<'_, i64>,
        ed: PyReadonlyArray1<'_, i64>,
        lower: Vec<f64>,
        upper: Vec<f64>,
        per_decade: usize,
        omega: Option<Vec<f64>>,
        constraints: Vec<(i64, f64, f64)>,
        penalty: f64,
    ) -> PyResult<Self> {
        let cons = constraints
            .iter()
            .map(|&(k, bound, wmax)| {
                let kind = match k {
                    0 => LoopKind::Sensitivity,
                    1 => LoopKind::Complementary,
                    2 => LoopKind::Disk,
                    k => {
                        return Err(PyValueError::new_err(format!(
                            "constraints: unknown kind {k} (0 S, 1 T, 2 S - T)"
                        )))
                    }
                };
                LoopConstraint::new(kind, bound, wmax).map_err(to_py)
            })
            .collect::<PyResult<Vec<_>>>()?;
        if !(penalty.is_finite() && penalty > 0.0) {
            return Err(PyValueError::new_err(format!(
                "penalty must be positive, got {penalty}"
            )));
        }
        let tape = Tape::from_arrays(
            code.as_slice()?,
            a.as_slice()?,
            b.as_slice()?,
            value.as_slice()?,
            names.len(),
        )
        .map_err(to_py)?;
        let block = TunableSs::new(
            tape,
            shape.0,
            shape.1,
            shape.2,
            [
                entries("A", &ea)?,
                entries("B", &eb)?,
                entries("C", &ec)?,
                entries("D", &ed)?,
            ],
        )
        .map_err(to_py)?;
        let bounds = Bounds::new(lower, upper, &names).map_err(to_py)?;
        if !(4..=400).contains(&per_decade) {
            return Err(PyValueError::new_err(format!(
                "per_decade must be in [4, 400], got {per_decade}"
            )));
        }
        let gps = plants
            .iter()
            .enumerate()
            .map(|(i, p)| {
                GenPlant::new(
                    dmatrix(&p.0),
                    dmatrix(&p.1),
                    dmatrix(&p.2),
                    dmatrix(&p.3),
                    p.4,
                    p.5,
                    p.6,
                )
                .map_err(|e| PyValueError::new_err(format!("plants[{i}]: {e}")))
            })
            .collect::<PyResult<Vec<_>>>()?;
        let problem = py
            .allow_threads(|| {
                let grids = gps
                    .into_iter()
                    .map(|g| {
                        let w = match &omega {
                            Some(w) => w.clone(),
                            None => g.default_grid(per_decade)?,
                        };
                        PlantGrid::new(g, w)
                    })
                    .collect::<quadcore::Result<Vec<_>>>()?;
                let mut pr = Problem::new(grids, block, bounds, names)?;
                pr.constraints = cons;
                pr.penalty = penalty;
                Ok(pr)
            })
            .map_err(to_py)?;
        Ok(Self { problem })
    }

    /// Per plant at `theta`: dict of arrays `norm`, `omega` (rad/s), `stable`, `abscissa`, and `grad`
    /// (n_plants x n_params, d norm / d theta at each plant's peak).
    fn evaluate<'py>(&self, py: Python<'py>, theta: Vec<f64>) -> PyResult<Bound<'py, PyDict>> {
        let ev = py
            .allow_threads(|| self.problem.evaluate(&theta, true))
            .map_err(to_py)?;
        let np = theta.len();
        let out = PyDict::new(py);
        out.set_item("norm", PyArray1::from_iter(py, ev.iter().map(|e| e.norm)))?;
        out.set_item("omega", PyArray1::from_iter(py, ev.iter().map(|e| e.omega)))?;
        out.set_item("stable", ev.iter().map(|e| e.stable).collect::<Vec<_>>())?;
        out.set_item(
            "abscissa",
            PyArray1::from_iter(py, ev.iter().map(|e| e.abscissa)),
        )?;
        let rows: Vec<Vec<f64>> = ev
            .iter()
            .map(|e| {
                if e.grad.is_empty() {
                    vec![f64::NAN; np]
                } else {
                    e.grad.clone()
                }
            })
            .collect();
        out.set_item("grad", PyArray2::from_vec2(py, &rows)?)?;
        let cons: Vec<Vec<f64>> = ev.iter().map(|e| e.constraints.clone()).collect();
        out.set_item("constraints", cons)?;
        Ok(out)
    }

    /// Runs the starts `starts` (0 is `x0` itself) and returns one dict per start: `index`, `start`, `theta`,
    /// `f` (worst-case norm, inf for an unstable start), `iterations`, `evaluations`, `reason`.
    #[pyo3(signature = (x0, starts, *, seed=0, spread=1.0, max_iter=200, ftol=1e-9))]
    #[allow(clippy::too_many_arguments)]
    fn solve<'py>(
        &self,
        py: Python<'py>,
        x0: Vec<f64>,
        starts: Vec<u64>,
        seed: u64,
        spread: f64,
        max_iter: usize,
        ftol: f64,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        if !(spread.is_finite() && spread >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "spread must be a non-negative number, got {spread}"
            )));
        }
        if !(ftol.is_finite() && ftol >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "ftol must be >= 0, got {ftol}"
            )));
        }
        let opts = SolveOptions {
            bfgs: BfgsOptions {
                max_iter,
                ftol,
                ..BfgsOptions::default()
            },
            spread,
            seed,
        };
        let res = py
            .allow_threads(|| self.problem.solve(&x0, &starts, &opts))
            .map_err(to_py)?;
        res.into_iter()
            .map(|r| {
                Ok(dict_of!(py, r, {
                    index, start, theta, f, iterations, evaluations, reason
                }))
            })
            .collect()
    }

    /// The frequency grid of plant `i` (rad/s).
    fn grid<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let pg = self.problem.plants.get(i).ok_or_else(|| {
            PyValueError::new_err(format!(
                "i = {i}: there are {} plants",
                self.problem.plants.len()
            ))
        })?;
        Ok(PyArray1::from_slice(py, &pg.omega))
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<HinfStructProblem>()
}
