//! Identification: frequency-response estimation (`frf`), stable continuous transfer-function fitting
//! (`fitting`), time-domain simulation and fit percent (`simulate`), delay by correlation analysis (`delay`),
//! and the parallel campaign call (`batch`).

pub mod batch;
pub mod delay;
mod fft;
pub mod fitting;
pub mod frf;
pub mod output_error;
pub mod simulate;

pub use batch::{fit_batch, identify, structures, FitItem, FitRow, Record};
pub use delay::{estimate_delay, estimate_delay_frf, DelayEstimate, PhaseDelay, DELAY_STRUCTURES};
pub use fitting::{fit_frequency_response, FitData, FitOptions, TfFit};
pub use frf::{estimate_frf, Averaging, Frf, FrfOptions};
pub use output_error::{fit_output_error, OeOptions, Uncertainty};
pub use simulate::{
    discretize, fit_percent, lags_sse, residual, residual_lags, simulate_tf, whitened_sse, Hold,
    ResidualLags, SimOptions,
};
