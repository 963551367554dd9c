//! Binding of the nonlinear attitude simulator (`quadcore::sim`): parameters cross as a flat dict of floats
//! (arrays as lists), flights come back as a dict of numpy arrays.

use numpy::{IntoPyArray, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use quadcore::sim::{self, Airframe, Axis};
use quadcore::QuadError;

use crate::conversion::{array, dict_of, ModelArg, Wrap};
use crate::errors::to_py;

/// Scalar fields: (name, getter, setter).
type Scalar = (&'static str, fn(&Airframe) -> f64, fn(&mut Airframe, f64));

/// The [`Scalar`] of a field whose dict key is its name, or `key: path` for a nested field, so key and field are
/// written once.
macro_rules! scalar {
    ($key:ident) => {
        scalar!($key: $key)
    };
    ($key:ident: $($path:ident).+) => {
        (stringify!($key), |p| p.$($path).+, |p, v| p.$($path).+ = v)
    };
}

const SCALARS: &[Scalar] = &[
    scalar!(mass),
    scalar!(max_total_thrust),
    scalar!(arm_length),
    scalar!(omega_max),
    scalar!(drag_factor),
    scalar!(rotor_inertia),
    scalar!(thrust_drift),
    scalar!(u_min),
    scalar!(u_max),
    scalar!(roll_kp: roll.kp),
    scalar!(roll_kd: roll.kd),
    scalar!(roll_ki: roll.ki),
    scalar!(roll_kr: roll.kr),
    scalar!(pitch_kp: pitch.kp),
    scalar!(pitch_kd: pitch.kd),
    scalar!(pitch_ki: pitch.ki),
    scalar!(pitch_kr: pitch.kr),
    scalar!(yaw_kp),
    scalar!(yaw_kd),
    scalar!(integral_limit),
    scalar!(control_rate),
    scalar!(internal_rate),
    scalar!(angle_noise),
    scalar!(gyro_noise),
    scalar!(wind_std),
    scalar!(wind_tau),
];

const VECTORS: &[&str] = &["inertia", "rotor_pole", "cog_offset", "wind_mean"];

fn vector_mut<'a>(p: &'a mut Airframe, name: &str) -> &'a mut [f64] {
    match name {
        "inertia" => &mut p.inertia,
        "rotor_pole" => &mut p.rotor_pole,
        "cog_offset" => &mut p.cog_offset,
        _ => &mut p.wind_mean,
    }
}

/// Airframe from a dict of overrides on the defaults; unknown keys and wrong types are errors.
pub fn airframe_from_dict(d: Option<&Bound<'_, PyDict>>) -> PyResult<Airframe> {
    let mut p = Airframe::default();
    let Some(d) = d else { return Ok(p) };
    for (k, v) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err("params keys must be str"))?;
        if let Some((_, _, set)) = SCALARS.iter().find(|(n, _, _)| *n == key) {
            let x: f64 = v.extract().map_err(|_| {
                PyTypeError::new_err(format!("params[{key:?}] must be a real number"))
            })?;
            set(&mut p, x);
        } else if VECTORS.contains(&key.as_str()) {
            let xs: Vec<f64> = v.extract().map_err(|_| {
                PyTypeError::new_err(format!("params[{key:?}] must be a sequence of numbers"))
            })?;
            let slot = vector_mut(&mut p, &key);
            if xs.len() != slot.len() {
                return Err(PyValueError::new_err(format!(
                    "params[{key:?}] needs {} values, got {}",
                    slot.len(),
                    xs.len()
                )));
            }
            slot.copy_from_slice(&xs);
        } else {
            return Err(PyValueError::new_err(format!(
                "unknown simulator parameter {key:?}"
            )));
        }
    }
    p.validate().map_err(to_py)?;
    Ok(p)
}

/// The default parameters as a flat dict (the Python `Airframe` mirror reads its defaults from here).
#[pyfunction]
fn airframe_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let mut p = Airframe::default();
    let d = PyDict::new(py);
    for (name, get, _) in SCALARS {
        d.set_item(*name, get(&p))?;
    }
    for name in VECTORS {
        d.set_item(*name, vector_mut(&mut p, name).to_vec())?;
    }
    Ok(d)
}

/// Validates a parameter dict (raises ValueError/TypeError naming the field).
#[pyfunction]
#[pyo3(signature = (params=None))]
fn airframe_validate(params: Option<&Bound<'_, PyDict>>) -> PyResult<()> {
    airframe_from_dict(params).map(|_| ())
}

/// One flight; references at the control rate (one per tick) or empty for zero.
#[pyfunction]
#[pyo3(signature = (t_end, ref_roll, ref_pitch, params=None, seed=0))]
fn simulate_flight<'py>(
    py: Python<'py>,
    t_end: f64,
    ref_roll: Wrap<Vec<f64>>,
    ref_pitch: Wrap<Vec<f64>>,
    params: Option<&Bound<'py, PyDict>>,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let p = airframe_from_dict(params)?;
    let mut f = interruptible(py, |check| {
        sim::simulate_checked(&p, t_end, &ref_roll, &ref_pitch, seed, check)
    })?;
    let motors = motor_rows(py, std::mem::take(&mut f.motors))?;
    let out = dict_of!(py, f, {
        t => array, ref_roll => array, ref_pitch => array, roll => array, pitch => array, yaw => array,
        true_roll => array, true_pitch => array, cmd_roll => array, cmd_pitch => array,
    });
    out.set_item("motors", motors)?;
    Ok(out)
}

/// A flight's motor commands (row-major samples of the four motors) as an n x 4 numpy array.
fn motor_rows(py: Python<'_>, motors: Vec<f64>) -> PyResult<Bound<'_, PyArray2<f64>>> {
    let n = motors.len() / 4;
    motors.into_pyarray(py).reshape([n, 4])
}

/// Runs a core loop with the GIL released, handing it a `check` that re-takes the GIL to look for Ctrl-C (as
/// the Monte-Carlo's batches do; the loop is stopped with `Interrupted`). The Python error that stopped it
/// (KeyboardInterrupt) is raised first, else the loop's own error.
fn interruptible<T: Send>(
    py: Python<'_>,
    run: impl FnOnce(&mut dyn FnMut() -> quadcore::Result<()>) -> quadcore::Result<T> + Send,
) -> PyResult<T> {
    let mut err = None;
    let res = py.allow_threads(|| {
        run(&mut || {
            Python::with_gil(|py| py.check_signals()).map_err(|e| {
                err = Some(e);
                QuadError::Interrupted
            })
        })
    });
    if let Some(e) = err {
        return Err(e);
    }
    res.map_err(to_py)
}

/// An external rate controller `k` (model tuple, discrete at `dt`, inputs [rate setpoint, rate], output the
/// axis command) flown on both axes; `axis` follows `rate_ref` (rad/s, one sample per period) with
/// `disturbance` added to its command. Interruptible by Ctrl-C.
#[pyfunction]
#[pyo3(signature = (k, dt, axis, rate_ref, disturbance, params=None, seed=0))]
#[allow(clippy::too_many_arguments)]
fn fly_rate_controller<'py>(
    py: Python<'py>,
    k: ModelArg,
    dt: f64,
    axis: Wrap<Axis>,
    rate_ref: Wrap<Vec<f64>>,
    disturbance: Wrap<Vec<f64>>,
    params: Option<&Bound<'py, PyDict>>,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let p = airframe_from_dict(params)?;
    let k = k.model("k", Some(dt))?;
    let mut f = interruptible(py, |check| {
        sim::fly_rate_controller(&p, &k, axis.0, &rate_ref, &disturbance, seed, check)
    })?;
    let motors = motor_rows(py, std::mem::take(&mut f.motors))?;
    let out = dict_of!(py, f, {
        t => array, rate_ref => array, rate => array, true_rate => array, true_angle => array,
        command => array,
    });
    out.set_item("motors", motors)?;
    Ok(out)
}

/// Small-signal FRF (complex array) of the sampled inner loop, reference -> angle, at `omega` (rad/s).
#[pyfunction]
#[pyo3(signature = (axis, omega, params=None, amplitude=0.01))]
fn linear_frf<'py>(
    py: Python<'py>,
    axis: Wrap<Axis>,
    omega: Wrap<Vec<f64>>,
    params: Option<&Bound<'py, PyDict>>,
    amplitude: f64,
) -> PyResult<Bound<'py, numpy::PyArray1<numpy::Complex64>>> {
    let p = airframe_from_dict(params)?;
    let h = py
        .allow_threads(|| sim::linear_frf(&p, axis.0, &omega, amplitude))
        .map_err(to_py)?;
    let v: Vec<numpy::Complex64> = h
        .into_iter()
        .map(|(re, im)| numpy::Complex64::new(re, im))
        .collect();
    Ok(v.into_pyarray(py))
}

/// Steppable simulator for Python-side closed loops (e.g. an outer controller at 1 kHz).
#[pyclass(name = "FlightSim", module = "quadhinf._core")]
struct PyFlightSim {
    inner: sim::FlightSim,
}

#[pymethods]
impl PyFlightSim {
    #[new]
    #[pyo3(signature = (params=None, seed=0))]
    fn new(params: Option<&Bound<'_, PyDict>>, seed: u64) -> PyResult<Self> {
        let p = airframe_from_dict(params)?;
        Ok(PyFlightSim {
            inner: sim::FlightSim::new(&p, seed).map_err(to_py)?,
        })
    }

    /// Integrates dt seconds holding the references (rad).
    fn advance(&mut self, dt: f64, ref_roll: f64, ref_pitch: f64) -> PyResult<()> {
        self.inner.advance(dt, ref_roll, ref_pitch).map_err(to_py)
    }

    /// Integrates dt seconds under external roll/pitch axis commands (the built-in roll/pitch loop bypassed).
    fn advance_commanded(&mut self, dt: f64, cmd_roll: f64, cmd_pitch: f64) -> PyResult<()> {
        self.inner
            .advance_commanded(dt, cmd_roll, cmd_pitch)
            .map_err(to_py)
    }

    /// Gyro (roll, pitch) rates in rad/s from the latest IMU sample.
    fn gyro(&self) -> (f64, f64) {
        self.inner.gyro()
    }

    /// Measured (roll, pitch) in rad.
    fn angles(&self) -> (f64, f64) {
        self.inner.angles()
    }

    /// True (roll, pitch) in rad.
    fn true_angles(&self) -> (f64, f64) {
        self.inner.true_angles()
    }

    /// Motor commands 1..4 (normalised).
    fn motor_commands(&self) -> [f64; 4] {
        self.inner.motor_commands()
    }

    /// Inner-loop axis commands (roll, pitch, yaw) of the last tick.
    fn axis_commands(&self) -> [f64; 3] {
        self.inner.axis_commands()
    }

    /// Rotor speeds W1..W4 (rad/s).
    fn rotor_speeds(&self) -> [f64; 4] {
        self.inner.rotor_speeds()
    }

    /// Back to t = 0 at hover with the original seed.
    fn reset(&mut self) {
        self.inner.reset()
    }

    #[getter]
    fn time(&self) -> f64 {
        self.inner.time()
    }

    #[getter]
    fn internal_step(&self) -> f64 {
        self.inner.internal_step()
    }

    #[getter]
    fn control_period(&self) -> f64 {
        self.inner.control_period()
    }

    fn __repr__(&self) -> String {
        format!(
            "FlightSim(t={:.4} s, step={} s, loop={} Hz)",
            self.inner.time(),
            self.inner.internal_step(),
            1.0 / self.inner.control_period()
        )
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(airframe_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(airframe_validate, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_flight, m)?)?;
    m.add_function(wrap_pyfunction!(linear_frf, m)?)?;
    m.add_function(wrap_pyfunction!(fly_rate_controller, m)?)?;
    m.add_class::<PyFlightSim>()?;
    Ok(())
}
