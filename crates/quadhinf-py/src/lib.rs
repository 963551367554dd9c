//! `quadhinf._core`: thin pyo3 wrappers over quadcore. One file per area; each registers its own functions.

use pyo3::prelude::*;

mod blackbox;
mod errors;
mod flight;
mod fmu;
mod hinfnorm;
mod ident;
mod monte_carlo;
mod mu;
mod runtime;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    blackbox::register(m)?;
    flight::register(m)?;
    fmu::register(m)?;
    hinfnorm::register(m)?;
    ident::register(m)?;
    monte_carlo::register(m)?;
    mu::register(m)?;
    runtime::register(m)?;
    Ok(())
}
