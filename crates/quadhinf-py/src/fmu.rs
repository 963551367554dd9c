//! The FMU library built from `fmu/` by build.rs, embedded so exporting an FMU needs no Rust toolchain.

use pyo3::prelude::*;
use pyo3::types::PyBytes;

static FMU_BINARY: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/quadfmu-binary"));

/// The FMI 2.0 platform directory (under `binaries/`) and file suffix of the embedded library.
const PLATFORM: (&str, &str) = if cfg!(target_os = "windows") {
    (
        if cfg!(target_pointer_width = "64") {
            "win64"
        } else {
            "win32"
        },
        ".dll",
    )
} else if cfg!(target_os = "macos") {
    ("darwin64", ".dylib")
} else {
    (
        if cfg!(target_pointer_width = "64") {
            "linux64"
        } else {
            "linux32"
        },
        ".so",
    )
};

/// The embedded FMU shared library (bytes of `binaries/<platform>/<id><suffix>`).
#[pyfunction]
fn fmu_binary(py: Python<'_>) -> Bound<'_, PyBytes> {
    PyBytes::new(py, FMU_BINARY)
}

/// `(platform_dir, suffix)` of the embedded library, e.g. `("linux64", ".so")`.
#[pyfunction]
fn fmu_platform() -> (&'static str, &'static str) {
    PLATFORM
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(fmu_binary, m)?)?;
    m.add_function(wrap_pyfunction!(fmu_platform, m)?)?;
    Ok(())
}
