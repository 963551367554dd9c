//! Binding of the Monte-Carlo runs (`quadcore::sim::monte_carlo`): runs in parallel with the GIL released,
//! checks Ctrl-C and reports progress between batches, returns per-run numpy columns and the kept traces.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use quadcore::error::try_with_capacity;
use quadcore::sim::monte_carlo::{
    drive, AirframeSampler, Campaign, LinearMc, NonlinearMc, RunMetrics, Scenario, Trace,
};
use quadcore::sim::uncertainty_sampling::DeltaSampler;
use quadcore::sim::Axis;
use quadcore::QuadError;

use crate::conversion::{array, dict_of, ModelArg, RunSettings, Wrap};
use crate::errors::to_py;
use crate::flight::airframe_from_dict;
use crate::runtime::PyController;

/// Per-run result columns, filled batch by batch (no n x steps arrays); the field names are the result's keys.
struct Columns {
    overshoot: Vec<f64>,
    settling_time: Vec<f64>,
    iae: Vec<f64>,
    u_peak: Vec<f64>,
    disturbance_peak: Vec<f64>,
    stable: Vec<bool>,
    delta_kind: Vec<u8>,
    // float32: the draws are diagnostics (a run is reproduced exactly from its seed and index), and 8 bytes less
    // per run keeps n = 1e6 well inside the memory budget.
    delta_gain: Vec<f32>,
    delta_corner: Vec<f32>,
}

impl Columns {
    fn new(n: usize) -> quadcore::Result<Self> {
        fn column<T>(n: usize) -> quadcore::Result<Vec<T>> {
            try_with_capacity("the per-run results of n runs", n)
        }
        Ok(Self {
            overshoot: column(n)?,
            settling_time: column(n)?,
            iae: column(n)?,
            u_peak: column(n)?,
            disturbance_peak: column(n)?,
            stable: column(n)?,
            delta_kind: column(n)?,
            delta_gain: column(n)?,
            delta_corner: column(n)?,
        })
    }

    fn push(&mut self, rs: &[RunMetrics]) {
        for m in rs {
            self.overshoot.push(m.overshoot);
            self.settling_time.push(m.settling_time);
            self.iae.push(m.iae);
            self.u_peak.push(m.u_peak);
            self.disturbance_peak.push(m.disturbance_peak);
            self.stable.push(m.stable);
            self.delta_kind.push(m.delta.kind as u8);
            self.delta_gain.push(m.delta.gain as f32);
            self.delta_corner.push(m.delta.corner as f32);
        }
    }

    fn into_dict<'py>(
        self,
        py: Python<'py>,
        traces: Vec<(usize, Trace)>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let d = dict_of!(py, self, {
            overshoot => array, settling_time => array, iae => array, u_peak => array,
            disturbance_peak => array, stable => array, delta_kind => array, delta_gain => array,
            delta_corner => array
        });
        let list = PyList::empty(py);
        for (index, t) in traces {
            let td = dict_of!(py, t, { r => array, y => array, u => array });
            td.set_item("index", index)?;
            list.append(td)?;
        }
        d.set_item("traces", list)?;
        Ok(d)
    }
}

/// Runs `start .. start + n` of `mc` with the GIL released, batch by batch; between batches, re-takes the GIL to
/// check Ctrl-C and call `progress(done, n)`.
fn execute(
    py: Python<'_>,
    (n, batch, start): (usize, usize, usize),
    progress: Option<PyObject>,
    mc: &impl Campaign,
) -> PyResult<Columns> {
    let mut cols = Columns::new(n).map_err(to_py)?;
    let mut py_err: Option<PyErr> = None;
    let res = py.allow_threads(|| {
        drive(
            n,
            batch,
            |s, out| mc.run_batch(start + s, out),
            |s, rs| {
                cols.push(rs);
                Python::with_gil(|py| -> quadcore::Result<()> {
                    let r = py.check_signals().and_then(|_| match &progress {
                        Some(cb) => cb.call1(py, (s + rs.len(), n)).map(|_| ()),
                        None => Ok(()),
                    });
                    r.map_err(|e| {
                        py_err = Some(e);
                        QuadError::Interrupted
                    })
                })
            },
        )
    });
    if let Some(e) = py_err {
        return Err(e);
    }
    res.map_err(to_py)?;
    Ok(cols)
}

/// Runs `n` runs of `mc` from `start` with progress, then re-runs the first `keep` of them with traces (a run is
/// a pure function of its index, so the traced re-run is the same run), and returns the result columns as a dict.
fn run_and_trace<'py>(
    py: Python<'py>,
    (n, batch, start, keep): (usize, usize, usize, usize),
    progress: Option<PyObject>,
    mc: &impl Campaign,
) -> PyResult<Bound<'py, PyDict>> {
    let cols = execute(py, (n, batch, start), progress, mc)?;
    let traces = py
        .allow_threads(|| {
            (start..(start + n).min(keep))
                .map(|i| {
                    let mut t = Trace::with_steps(mc.n_steps())?;
                    mc.run(i, Some(&mut t));
                    Ok((i, t))
                })
                .collect::<quadcore::Result<Vec<_>>>()
        })
        .map_err(to_py)?;
    cols.into_dict(py, traces)
}

fn check_n(n: i64, start: i64, keep: i64) -> PyResult<(usize, usize, usize)> {
    if n <= 0 {
        return Err(PyValueError::new_err(format!(
            "n must be a positive number of runs, got {n}"
        )));
    }
    if start < 0 || keep < 0 {
        return Err(PyValueError::new_err("start and keep must be non-negative"));
    }
    Ok((n as usize, start as usize, keep as usize))
}

/// Linear Monte-Carlo of G (1 + W Delta) under the controller `k`; runs start .. start + n of the settings' seed.
#[pyfunction]
#[pyo3(signature = (g, w, k, settings, *, n, nominal, start = 0, corner = (1.0, 1000.0), progress = None,
                    batch = 8192, check_poles = true))]
#[allow(clippy::too_many_arguments)]
fn monte_carlo_linear<'py>(
    py: Python<'py>,
    g: ModelArg,
    w: ModelArg,
    k: &PyController,
    settings: RunSettings,
    n: i64,
    nominal: bool,
    start: i64,
    corner: (f64, f64),
    progress: Option<PyObject>,
    batch: usize,
    check_poles: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (n, start, keep) = check_n(n, start, settings.keep)?;
    let sc = Scenario {
        check_poles,
        ..settings.scenario(1.0)
    };
    let sampler = DeltaSampler::new(corner.0, corner.1).map_err(to_py)?;
    let mc = LinearMc::new(
        g.siso("G", None)?,
        w.siso("W", None)?,
        k.base(),
        sc,
        sampler,
        nominal,
    )
    .map_err(to_py)?;
    run_and_trace(py, (n, batch, start, keep), progress, &mc)
}

/// Nonlinear Monte-Carlo: `k` drives the `axis` reference (a step of `step` rad) of the attitude simulator,
/// airframes randomised by `spread` and `cog`.
#[pyfunction]
#[pyo3(signature = (k, settings, *, axis, n, airframe = None, spread = 0.1, cog = 0.0, step = 0.1, start = 0,
                    progress = None, batch = 256))]
#[allow(clippy::too_many_arguments)]
fn monte_carlo_nonlinear<'py>(
    py: Python<'py>,
    k: &PyController,
    settings: RunSettings,
    axis: Wrap<Axis>,
    n: i64,
    airframe: Option<&Bound<'py, PyDict>>,
    spread: f64,
    cog: f64,
    step: f64,
    start: i64,
    progress: Option<PyObject>,
    batch: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let (n, start, keep) = check_n(n, start, settings.keep)?;
    let base = airframe_from_dict(airframe)?;
    let mc = NonlinearMc::new(
        k.base(),
        axis.0,
        AirframeSampler { base, spread, cog },
        settings.scenario(step),
    )
    .map_err(to_py)?;
    run_and_trace(py, (n, batch, start, keep), progress, &mc)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(monte_carlo_linear, m)?)?;
    m.add_function(wrap_pyfunction!(monte_carlo_nonlinear, m)?)?;
    Ok(())
}
