//! `quadhinf._core`: thin pyo3 wrappers over quadcore. One file per area; each registers its own functions.
//! Arguments become core values in `conversion` (no hand marshalling); the stub `python/quadhinf/_core.pyi`
//! documents every name and result schema (checked by `tests/test_core_stub.py`).

use pyo3::prelude::*;

mod conversion;
mod errors;
mod flight;
mod fmu;
mod hinfnorm;
mod hinfstruct;
mod ident;
mod logs;
mod monte_carlo;
mod mu;
mod runtime;
mod ssv;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    flight::register(m)?;
    fmu::register(m)?;
    hinfnorm::register(m)?;
    hinfstruct::register(m)?;
    ident::register(m)?;
    logs::register(m)?;
    monte_carlo::register(m)?;
    mu::register(m)?;
    runtime::register(m)?;
    ssv::register(m)?;
    Ok(())
}
