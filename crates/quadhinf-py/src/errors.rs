//! Turns core errors into Python exceptions.

use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyValueError};
use pyo3::PyErr;
use quadcore::QuadError;

#[allow(dead_code)] // the area modules call it
pub fn to_py(e: QuadError) -> PyErr {
    match e {
        QuadError::InvalidInput(m) => PyValueError::new_err(m),
        QuadError::Numerical(m) => PyRuntimeError::new_err(m),
        QuadError::Interrupted => PyKeyboardInterrupt::new_err("interrupted"),
    }
}
