//! Flight-log decoding for `quadhinf.io`: blackbox frames (`quadcore::blackbox`; the Python side reads the text
//! headers itself and applies the units) and the DataFlash / ULog message walks (`quadcore::logscan`).

use crate::conversion::{array, dict_of};
use crate::errors::to_py;
use numpy::ndarray::Array2;
use numpy::IntoPyArray;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use quadcore::{blackbox, logscan};

/// Byte offsets of the logs (one per arming) in a blackbox file's bytes.
#[pyfunction]
fn blackbox_log_starts(data: &[u8]) -> Vec<usize> {
    blackbox::log_starts(data)
}

/// Decode log `index` (0-based) of a blackbox file: a dict with `names` (`time` in us first, then the main-frame
/// fields), `values` (frames x fields, float64, raw firmware units), `ended` (an end-of-log event closed it),
/// `corrupt_frames`, `bytes_read`, `bytes_total` (of the log's data section) and `resumes`.
#[pyfunction]
fn blackbox_decode<'py>(
    py: Python<'py>,
    data: &[u8],
    index: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let log = py
        .allow_threads(|| blackbox::decode(data, index))
        .map_err(to_py)?;
    let values: Vec<f64> = log.values.iter().map(|&v| v as f64).collect();
    let values = Array2::from_shape_vec((log.frames, log.names.len()), values)
        .map_err(|e| PyValueError::new_err(format!("blackbox frames: {e}")))?;
    let out = dict_of!(py, log, { names, ended, corrupt_frames, bytes_read, bytes_total, resumes });
    out.set_item("values", values.into_pyarray(py))?;
    Ok(out)
}

/// Walk a DataFlash log: a dict with `offsets` (uint64) and `types` (uint8) of every message, `skipped` bytes,
/// `skip_places`, `first_skip` (or None) and `cut_short` (`(offset, type, length)` of a last message running
/// past the end, or None).
#[pyfunction]
fn dataflash_walk<'py>(py: Python<'py>, data: &[u8]) -> PyResult<Bound<'py, PyDict>> {
    let w = py.allow_threads(|| logscan::dataflash_walk(data));
    Ok(dict_of!(py, w, {
        offsets => array, types => array, skipped, skip_places, first_skip, cut_short
    }))
}

/// Follow a ULog's message headers: `(offset reached, how)` with how one of "complete", "cut", "corrupt".
#[pyfunction]
fn ulog_walk(py: Python<'_>, data: &[u8]) -> (usize, &'static str) {
    let (off, end) = py.allow_threads(|| logscan::ulog_walk(data));
    let how = match end {
        logscan::UlogEnd::Complete => "complete",
        logscan::UlogEnd::CutShort => "cut",
        logscan::UlogEnd::Corrupt => "corrupt",
    };
    (off, how)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(dataflash_walk, m)?)?;
    m.add_function(wrap_pyfunction!(ulog_walk, m)?)?;
    m.add_function(wrap_pyfunction!(blackbox_log_starts, m)?)?;
    m.add_function(wrap_pyfunction!(blackbox_decode, m)?)?;
    Ok(())
}
