//! Identification bindings: FRF estimation, transfer-function fitting (single and batch), simulation,
//! fit percent, delay. Heavy work runs with the GIL released.

use crate::conversion::{complex_from_parts, Wrap};
use crate::errors::to_py;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use quadcore::ident::{
    self, Averaging, FitItem, FitOptions, FitRow, Frf, FrfOptions, Hold, Record, SimOptions, TfFit,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

fn frf_dict<'py>(py: Python<'py>, f: &Frf) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("omega", PyArray1::from_slice(py, &f.omega))?;
    d.set_item("response", PyArray1::from_slice(py, &f.response))?;
    d.set_item("coherence", PyArray1::from_slice(py, &f.coherence))?;
    d.set_item("ref_power", PyArray1::from_slice(py, &f.ref_power))?;
    d.set_item("band_hz", f.band_hz)?;
    d.set_item(
        "averaging",
        match f.averaging {
            Averaging::Periods => "periods",
            Averaging::Welch => "welch",
        },
    )?;
    d.set_item("n_averages", f.n_averages)?;
    d.set_item("segment", f.segment)?;
    Ok(d)
}

fn fit_dict<'py>(py: Python<'py>, f: &TfFit, d: &Bound<'py, PyDict>) -> PyResult<()> {
    d.set_item("num", PyArray1::from_slice(py, &f.num))?;
    d.set_item("den", PyArray1::from_slice(py, &f.den))?;
    d.set_item("poles", PyArray1::from_slice(py, &f.poles))?;
    d.set_item("zeros", PyArray1::from_slice(py, &f.zeros))?;
    d.set_item("delay", f.delay)?;
    d.set_item("cost", f.cost)?;
    d.set_item("vf_iterations", f.vf_iterations)?;
    d.set_item("lm_iterations", f.lm_iterations)?;
    d.set_item("converged", f.converged)?;
    d.set_item("reason", &f.reason)?;
    match &f.uncertainty {
        Some(u) => {
            let ud = PyDict::new(py);
            ud.set_item("time_domain", u.time_domain)?;
            ud.set_item("n_samples", u.n_samples)?;
            ud.set_item("sse", u.sse)?;
            ud.set_item("n_params", u.n_params)?;
            ud.set_item("noise_variance", u.noise_variance)?;
            ud.set_item("dc_gain_std", u.dc_gain_std)?;
            ud.set_item("pole_std", PyArray1::from_slice(py, &u.pole_std))?;
            ud.set_item("zero_std", PyArray1::from_slice(py, &u.zero_std))?;
            ud.set_item("delay_std", u.delay_std)?;
            d.set_item("uncertainty", ud)?;
        }
        None => d.set_item("uncertainty", py.None())?,
    }
    Ok(())
}

fn row_dict<'py>(py: Python<'py>, r: &FitRow) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("index", r.item)?;
    d.set_item("n_poles", r.n_poles)?;
    d.set_item("n_zeros", r.n_zeros)?;
    match &r.fit {
        Ok(f) => {
            fit_dict(py, f, &d)?;
            d.set_item("error", py.None())?;
        }
        Err(e) => d.set_item("error", e.to_string())?,
    }
    match &r.fit_percent {
        Some(Ok(v)) => {
            d.set_item("fit_percent", *v)?;
            d.set_item("fit_percent_error", py.None())?;
        }
        Some(Err(e)) => {
            d.set_item("fit_percent", f64::NAN)?;
            d.set_item("fit_percent_error", e.to_string())?;
        }
        None => {
            d.set_item("fit_percent", f64::NAN)?;
            d.set_item("fit_percent_error", py.None())?;
        }
    }
    d.set_item("frf_error", r.frf_error)?;
    match &r.residual {
        Some(Ok(l)) => d.set_item(
            "residual_lags",
            (l.sums.clone(), l.head.clone(), l.tail.clone(), l.n),
        )?,
        _ => d.set_item("residual_lags", py.None())?,
    }
    Ok(d)
}

/// The rows of a batch as a list of dicts.
fn row_list<'py>(py: Python<'py>, rows: &[FitRow]) -> PyResult<Bound<'py, PyList>> {
    let rl = PyList::empty(py);
    for r in rows {
        rl.append(row_dict(py, r)?)?;
    }
    Ok(rl)
}

fn sim_options(hold: Wrap<Hold>, estimate_initial: bool) -> SimOptions {
    SimOptions {
        hold: hold.0,
        estimate_initial,
    }
}

fn fit_options(
    vf_iterations: usize,
    lm_iterations: usize,
    tolerance: f64,
    delay: f64,
    refine_time: usize,
    refine_delay: bool,
    residual_lags: usize,
) -> PyResult<FitOptions> {
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(PyValueError::new_err(format!(
            "tolerance must be positive, got {tolerance}"
        )));
    }
    // Each lag costs a pass over the record per row: bounded before any work.
    if residual_lags > MAX_RESIDUAL_LAGS {
        return Err(PyValueError::new_err(format!(
            "residual_lags must be at most {MAX_RESIDUAL_LAGS}, got {residual_lags}"
        )));
    }
    Ok(FitOptions {
        vf_iterations,
        lm_iterations,
        tolerance,
        delay,
        refine_time,
        refine_delay,
        residual_lags,
        cancel: None,
    })
}

/// Most residual lags a batch keeps per row (the whitened criteria's noise models have order 20 at most).
const MAX_RESIDUAL_LAGS: usize = 1000;

/// Runs a parallel batch `job` with the GIL released on a helper thread while this (the main) thread checks for
/// Ctrl-C every 50 ms, with the same check as the Monte-Carlo's batches and flight.rs's `interruptible` (which
/// hand it to a sequential loop; a rayon batch's tasks run on worker threads, where Python sees no signals): on
/// an interrupt the batch's cancel flag stops the fits not yet started and the KeyboardInterrupt is raised.
fn cancellable_batch<T: Send>(
    py: Python<'_>,
    fit: &mut FitOptions,
    job: impl FnOnce(&FitOptions) -> T + Send,
) -> PyResult<T> {
    let flag = Arc::new(AtomicBool::new(false));
    fit.cancel = Some(flag.clone());
    let fit = &*fit;
    let mut py_err: Option<PyErr> = None;
    let out = py.allow_threads(|| {
        std::thread::scope(|scope| {
            let (tx, rx) = mpsc::channel();
            let worker = scope.spawn(move || {
                let r = job(fit);
                let _ = tx.send(());
                r
            });
            while let Err(mpsc::RecvTimeoutError::Timeout) =
                rx.recv_timeout(Duration::from_millis(50))
            {
                if py_err.is_none() {
                    if let Err(e) = Python::with_gil(|py| py.check_signals()) {
                        py_err = Some(e);
                        flag.store(true, Ordering::Relaxed);
                    }
                }
            }
            worker.join()
        })
    });
    if let Some(e) = py_err {
        return Err(e);
    }
    out.map_err(|_| PyValueError::new_err("identification batch panicked"))
}

/// H1 frequency-response estimate of reference `u` -> output `y` (sample time `dt`, s).
#[pyfunction]
#[pyo3(name = "ident_estimate_frf")]
#[pyo3(signature = (u, y, dt, *, fmin_hz=None, fmax_hz=None, segment=None, detect_period=true,
                    coherence_min=0.5, excitation_rel=1e-3))]
#[allow(clippy::too_many_arguments)]
fn estimate_frf<'py>(
    py: Python<'py>,
    u: Wrap<Vec<f64>>,
    y: Wrap<Vec<f64>>,
    dt: f64,
    fmin_hz: Option<f64>,
    fmax_hz: Option<f64>,
    segment: Option<usize>,
    detect_period: bool,
    coherence_min: f64,
    excitation_rel: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = FrfOptions {
        fmin_hz,
        fmax_hz,
        segment,
        detect_period,
        coherence_min,
        excitation_rel,
    };
    let f = py
        .allow_threads(|| ident::estimate_frf(&u, &y, dt, &opts))
        .map_err(to_py)?;
    frf_dict(py, &f)
}

/// One stable transfer-function fit to frequency data (`re` + j `im` at `omega` rad/s, residual `weights`).
#[pyfunction]
#[pyo3(name = "ident_fit_frequency_response")]
#[pyo3(signature = (omega, re, im, weights, n_poles, n_zeros, *, delay=0.0, vf_iterations=30,
                    lm_iterations=100, tolerance=1e-9))]
#[allow(clippy::too_many_arguments)]
fn fit_frequency_response<'py>(
    py: Python<'py>,
    omega: Wrap<Vec<f64>>,
    re: Wrap<Vec<f64>>,
    im: Wrap<Vec<f64>>,
    weights: Wrap<Vec<f64>>,
    n_poles: usize,
    n_zeros: usize,
    delay: f64,
    vf_iterations: usize,
    lm_iterations: usize,
    tolerance: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let h = complex_from_parts(&re, &im)?;
    let opts = fit_options(vf_iterations, lm_iterations, tolerance, delay, 0, false, 0)?;
    let f = py
        .allow_threads(|| {
            ident::fit_frequency_response(&omega, &h, &weights, n_poles, n_zeros, &opts)
        })
        .map_err(to_py)?;
    let d = PyDict::new(py);
    fit_dict(py, &f, &d)?;
    Ok(d)
}

/// A record `(u, y, dt)`: input and output samples and the sample time (s).
type RecordArg = (Wrap<Vec<f64>>, Wrap<Vec<f64>>, f64);

fn record_of((Wrap(u), Wrap(y), dt): RecordArg) -> Record {
    Record { u, y, dt }
}

fn structures_checked(structures: &[(usize, usize)]) -> PyResult<Vec<(usize, usize)>> {
    if structures.is_empty() {
        return Err(PyValueError::new_err("structures is empty"));
    }
    for &(p, z) in structures {
        if z > p || p == 0 {
            return Err(PyValueError::new_err(format!(
                "structure ({p} poles, {z} zeros) is invalid: need 1 <= n_poles and n_zeros <= n_poles"
            )));
        }
    }
    Ok(structures.to_vec())
}

/// The campaign call: FRF per record (`u`, `y`, `dt`), then every structure fitted to every FRF and its fit
/// percent on the record, all in parallel. `frf_options` is one dict per record (keys as `estimate_frf`).
#[pyfunction]
#[pyo3(name = "ident_identify")]
#[pyo3(signature = (records, structures, *, frf_options=None, delays=None, hold=Wrap(Hold::Foh), estimate_initial=true,
                    vf_iterations=30, lm_iterations=100, tolerance=1e-9, refine_time=0, refine_delay=false,
                    residual_lags=0))]
#[allow(clippy::too_many_arguments)]
fn identify<'py>(
    py: Python<'py>,
    records: Vec<RecordArg>,
    structures: Vec<(usize, usize)>,
    frf_options: Option<Vec<Bound<'py, PyDict>>>,
    delays: Option<Vec<f64>>,
    hold: Wrap<Hold>,
    estimate_initial: bool,
    vf_iterations: usize,
    lm_iterations: usize,
    tolerance: f64,
    refine_time: usize,
    refine_delay: bool,
    residual_lags: usize,
) -> PyResult<(Bound<'py, PyList>, Bound<'py, PyList>)> {
    let recs: Vec<Record> = records.into_iter().map(record_of).collect();
    let structs = structures_checked(&structures)?;
    let n = recs.len();
    let mut fopts = Vec::with_capacity(n);
    match frf_options {
        None => fopts.resize(n, FrfOptions::default()),
        Some(list) => {
            if list.len() != n {
                return Err(PyValueError::new_err(format!(
                    "frf_options has {} entries for {n} records",
                    list.len()
                )));
            }
            for d in list {
                let mut o = FrfOptions::default();
                for (k, v) in d.iter() {
                    let key: String = k.extract()?;
                    match key.as_str() {
                        "fmin_hz" => o.fmin_hz = v.extract()?,
                        "fmax_hz" => o.fmax_hz = v.extract()?,
                        "segment" => o.segment = v.extract()?,
                        "detect_period" => o.detect_period = v.extract()?,
                        "coherence_min" => o.coherence_min = v.extract()?,
                        "excitation_rel" => o.excitation_rel = v.extract()?,
                        other => {
                            return Err(PyValueError::new_err(format!(
                                "unknown FRF option {other:?}"
                            )))
                        }
                    }
                }
                fopts.push(o);
            }
        }
    }
    let delays = delays.unwrap_or_else(|| vec![0.0; n]);
    let mut fit = fit_options(
        vf_iterations,
        lm_iterations,
        tolerance,
        0.0,
        refine_time,
        refine_delay,
        residual_lags,
    )?;
    let sim = sim_options(hold, estimate_initial);
    let (frfs, rows) = cancellable_batch(py, &mut fit, |f| {
        ident::identify(&recs, &fopts, &delays, &structs, f, &sim)
    })?
    .map_err(to_py)?;
    let fl = PyList::empty(py);
    for f in &frfs {
        fl.append(frf_dict(py, f)?)?;
    }
    Ok((fl, row_list(py, &rows)?))
}

type ItemArg = (
    Wrap<Vec<f64>>,
    Wrap<Vec<f64>>,
    Wrap<Vec<f64>>,
    Wrap<Vec<f64>>,
    Option<RecordArg>,
    f64,
);

/// Batch fit of frequency data items `(omega, re, im, weights, record_or_None, delay)`.
#[pyfunction]
#[pyo3(name = "ident_fit_batch")]
#[pyo3(signature = (items, structures, *, hold=Wrap(Hold::Foh), estimate_initial=true, vf_iterations=30,
                    lm_iterations=100, tolerance=1e-9, refine_time=0, refine_delay=false, residual_lags=0))]
#[allow(clippy::too_many_arguments)]
fn fit_batch<'py>(
    py: Python<'py>,
    items: Vec<ItemArg>,
    structures: Vec<(usize, usize)>,
    hold: Wrap<Hold>,
    estimate_initial: bool,
    vf_iterations: usize,
    lm_iterations: usize,
    tolerance: f64,
    refine_time: usize,
    refine_delay: bool,
    residual_lags: usize,
) -> PyResult<Bound<'py, PyList>> {
    let structs = structures_checked(&structures)?;
    let mut its = Vec::with_capacity(items.len());
    for (Wrap(omega), Wrap(re), Wrap(im), Wrap(weights), rec, delay) in items {
        its.push(FitItem {
            omega,
            response: complex_from_parts(&re, &im)?,
            weights,
            record: rec.map(record_of),
            delay,
        });
    }
    let mut fit = fit_options(
        vf_iterations,
        lm_iterations,
        tolerance,
        0.0,
        refine_time,
        refine_delay,
        residual_lags,
    )?;
    let sim = sim_options(hold, estimate_initial);
    let rows = cancellable_batch(py, &mut fit, |f| ident::fit_batch(&its, &structs, f, &sim))?;
    row_list(py, &rows)
}

/// Simulates num/den (descending powers of s) with input delay on `u` sampled every `dt` s, from rest.
#[pyfunction]
#[pyo3(name = "ident_simulate_tf")]
#[pyo3(signature = (num, den, u, dt, *, delay=0.0, hold=Wrap(Hold::Foh)))]
fn simulate_tf<'py>(
    py: Python<'py>,
    num: Wrap<Vec<f64>>,
    den: Wrap<Vec<f64>>,
    u: Wrap<Vec<f64>>,
    dt: f64,
    delay: f64,
    hold: Wrap<Hold>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let y = py
        .allow_threads(|| ident::simulate_tf(&num, &den, delay, &u, dt, hold.0))
        .map_err(to_py)?;
    Ok(PyArray1::from_vec(py, y))
}

/// NRMSE fit percent of num/den simulated on `u` against `y` (MATLAB `compare`).
#[pyfunction]
#[pyo3(name = "ident_fit_percent")]
#[pyo3(signature = (num, den, u, y, dt, *, delay=0.0, hold=Wrap(Hold::Foh), estimate_initial=true))]
#[allow(clippy::too_many_arguments)]
fn fit_percent(
    py: Python<'_>,
    num: Wrap<Vec<f64>>,
    den: Wrap<Vec<f64>>,
    u: Wrap<Vec<f64>>,
    y: Wrap<Vec<f64>>,
    dt: f64,
    delay: f64,
    hold: Wrap<Hold>,
    estimate_initial: bool,
) -> PyResult<f64> {
    let sim = sim_options(hold, estimate_initial);
    py.allow_threads(|| ident::fit_percent(&num, &den, delay, &u, &y, dt, &sim))
        .map_err(to_py)
}

/// Simulation error y - y_hat of num/den on `u` against `y` (initial state estimated by default).
#[pyfunction]
#[pyo3(name = "ident_residual")]
#[pyo3(signature = (num, den, u, y, dt, *, delay=0.0, hold=Wrap(Hold::Foh), estimate_initial=true))]
#[allow(clippy::too_many_arguments)]
fn residual<'py>(
    py: Python<'py>,
    num: Wrap<Vec<f64>>,
    den: Wrap<Vec<f64>>,
    u: Wrap<Vec<f64>>,
    y: Wrap<Vec<f64>>,
    dt: f64,
    delay: f64,
    hold: Wrap<Hold>,
    estimate_initial: bool,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let sim = sim_options(hold, estimate_initial);
    let e = py
        .allow_threads(|| ident::residual(&num, &den, delay, &u, &y, dt, &sim))
        .map_err(to_py)?;
    Ok(PyArray1::from_vec(py, e))
}

/// Whitened residual sums of squares of many models (num, den, delay) on one record, in parallel: for each,
/// (sum of squares, count) of its simulation error through the FIR `filt` ("valid" samples), or None where
/// the model cannot be simulated (as `ident_residual` raising).
#[pyfunction]
#[pyo3(name = "ident_whitened_sse")]
#[pyo3(signature = (models, u, y, dt, filt, *, hold=Wrap(Hold::Foh), estimate_initial=true))]
#[allow(clippy::too_many_arguments)]
#[allow(clippy::type_complexity)]
fn whitened_sse<'py>(
    py: Python<'py>,
    models: Vec<(Wrap<Vec<f64>>, Wrap<Vec<f64>>, f64)>,
    u: Wrap<Vec<f64>>,
    y: Wrap<Vec<f64>>,
    dt: f64,
    filt: Wrap<Vec<f64>>,
    hold: Wrap<Hold>,
    estimate_initial: bool,
) -> PyResult<Vec<Option<(f64, usize)>>> {
    let sim = sim_options(hold, estimate_initial);
    let ms: Vec<(&[f64], &[f64], f64)> = models
        .iter()
        .map(|(n, d, t)| (n.0.as_slice(), d.0.as_slice(), *t))
        .collect();
    let out = py
        .allow_threads(|| ident::whitened_sse(&ms, &u, &y, dt, &sim, &filt))
        .map_err(to_py)?;
    Ok(out.into_iter().map(|r| r.ok()).collect())
}

/// (sum of squares, count) of a residual through the FIR `filt` from the residual's lag products (a batch
/// row's `residual_lags`: sums, head, tail, length), as `ident_whitened_sse` computes it from the residual.
#[pyfunction]
#[pyo3(name = "ident_lags_sse")]
#[allow(clippy::type_complexity)]
fn lags_sse(
    lags: (Wrap<Vec<f64>>, Wrap<Vec<f64>>, Wrap<Vec<f64>>, usize),
    filt: Wrap<Vec<f64>>,
) -> PyResult<(f64, usize)> {
    let (Wrap(sums), Wrap(head), Wrap(tail), n) = lags;
    let r = ident::ResidualLags {
        sums,
        head,
        tail,
        n,
    };
    ident::lags_sse(&r, &filt).map_err(to_py)
}

/// Correlation-analysis delay estimate.
#[pyfunction]
#[pyo3(name = "ident_estimate_delay")]
#[pyo3(signature = (u, y, dt, *, decimate=1, max_lag=50, ar_order=10))]
#[allow(clippy::too_many_arguments)]
fn estimate_delay<'py>(
    py: Python<'py>,
    u: Wrap<Vec<f64>>,
    y: Wrap<Vec<f64>>,
    dt: f64,
    decimate: usize,
    max_lag: usize,
    ar_order: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let e = py
        .allow_threads(|| ident::estimate_delay(&u, &y, dt, decimate, max_lag, ar_order))
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("delay", e.delay)?;
    d.set_item("lag", e.lag)?;
    d.set_item("dt", e.dt)?;
    d.set_item("impulse", PyArray1::from_vec(py, e.impulse))?;
    d.set_item("threshold", e.threshold)?;
    Ok(d)
}

/// Delay as the phase excess over stable minimum-phase models, from frequency data.
#[pyfunction]
#[pyo3(name = "ident_estimate_delay_frf")]
#[pyo3(signature = (omega, re, im, weights, *, max_delay=0.25, step=0.008, structures=None, tie=0.1))]
#[allow(clippy::too_many_arguments)]
fn estimate_delay_frf<'py>(
    py: Python<'py>,
    omega: Wrap<Vec<f64>>,
    re: Wrap<Vec<f64>>,
    im: Wrap<Vec<f64>>,
    weights: Wrap<Vec<f64>>,
    max_delay: f64,
    step: f64,
    structures: Option<Vec<(usize, usize)>>,
    tie: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let h = complex_from_parts(&re, &im)?;
    let structs = match structures {
        Some(s) => structures_checked(&s)?,
        None => ident::DELAY_STRUCTURES.to_vec(),
    };
    let e = py
        .allow_threads(|| {
            ident::estimate_delay_frf(&omega, &h, &weights, max_delay, step, &structs, tie)
        })
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("delay", e.delay)?;
    d.set_item("n_poles", e.n_poles)?;
    d.set_item("n_zeros", e.n_zeros)?;
    d.set_item("cost", e.cost)?;
    d.set_item("grid", PyArray1::from_vec(py, e.grid))?;
    d.set_item("profile", PyArray1::from_vec(py, e.profile))?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(estimate_delay_frf, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_frf, m)?)?;
    m.add_function(wrap_pyfunction!(fit_frequency_response, m)?)?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    m.add_function(wrap_pyfunction!(fit_batch, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_tf, m)?)?;
    m.add_function(wrap_pyfunction!(fit_percent, m)?)?;
    m.add_function(wrap_pyfunction!(residual, m)?)?;
    m.add_function(wrap_pyfunction!(whitened_sse, m)?)?;
    m.add_function(wrap_pyfunction!(lags_sse, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_delay, m)?)?;
    Ok(())
}
