//! The 44 exported FMI 2.0 functions (25 common, 9 co-simulation, and the 10 model-exchange ones, which refuse:
//! this is a co-simulation FMU, but some importers bind every FMI 2.0 symbol when they load the library). Each one runs inside `catch_unwind` so a
//! panic never crosses the C ABI, checks its component against the live-instance registry (a stale or foreign
//! pointer is refused without being dereferenced), and checks the state machine before doing anything.
#![allow(clippy::missing_safety_doc)]

use crate::fmi2_types::*;
use crate::instance::Instance;
use crate::logging::{log_without_instance, Logger};
use crate::resources;
use crate::state_machine::{Call, State};
use std::ffi::CStr;
use std::os::raw::c_char;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr;
use std::sync::Mutex;

/// Addresses of the live instances. A plain static (no thread-local, nothing to destroy at unload).
static LIVE: Mutex<Vec<usize>> = Mutex::new(Vec::new());

fn live() -> std::sync::MutexGuard<'static, Vec<usize>> {
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// The instance behind `c`, if `c` is one this library made and has not freed.
unsafe fn instance<'a>(c: Fmi2Component) -> Option<&'a mut Instance> {
    if c.is_null() || !live().contains(&(c as usize)) {
        return None;
    }
    Some(&mut *(c as *mut Instance))
}

/// `inst` as a component of the live-instance registry.
fn register(inst: Instance) -> Fmi2Component {
    let p = Box::into_raw(Box::new(inst));
    live().push(p as usize);
    p as Fmi2Component
}

fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Run `f` and turn a panic into `fallback`.
fn guarded<T>(fallback: T, f: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(fallback)
}

/// The common frame of every function taking a component.
fn with_instance(
    c: Fmi2Component,
    name: &str,
    call: Call,
    f: impl FnOnce(&mut Instance) -> Result<Fmi2Status, String>,
) -> Fmi2Status {
    guarded(Fmi2Status::Error, || {
        let Some(inst) = (unsafe { instance(c) }) else {
            // Nothing to log to: the component is not ours.
            return Fmi2Status::Error;
        };
        if !call.is_allowed_in(inst.state) {
            inst.fail(&format!(
                "{name} is not allowed in state '{}'",
                inst.state.name()
            ));
            return Fmi2Status::Error;
        }
        inst.log.call(name);
        match catch_unwind(AssertUnwindSafe(|| f(&mut *inst))) {
            Ok(Ok(status)) => status,
            Ok(Err(msg)) => {
                inst.fail(&format!("{name}: {msg}"));
                Fmi2Status::Error
            }
            Err(payload) => {
                inst.fail(&format!(
                    "{name}: internal error: {}",
                    panic_text(&*payload)
                ));
                Fmi2Status::Error
            }
        }
    })
}

unsafe fn c_str(p: Fmi2String) -> Option<String> {
    (!p.is_null()).then(|| CStr::from_ptr(p).to_string_lossy().into_owned())
}

/// `(ptr, n)` as a slice; `n > 0` with a null pointer is the importer's error.
unsafe fn slice<'a, T>(p: *const T, n: usize, what: &str) -> Result<&'a [T], String> {
    if n == 0 {
        Ok(&[])
    } else if p.is_null() {
        Err(format!("{what} is NULL but {n} values were requested"))
    } else {
        Ok(std::slice::from_raw_parts(p, n))
    }
}

unsafe fn slice_mut<'a, T>(p: *mut T, n: usize, what: &str) -> Result<&'a mut [T], String> {
    if n == 0 {
        Ok(&mut [])
    } else if p.is_null() {
        Err(format!("{what} is NULL but {n} values were requested"))
    } else {
        Ok(std::slice::from_raw_parts_mut(p, n))
    }
}

fn out_ptr<'a, T>(p: *mut T, what: &str) -> Result<&'a mut T, String> {
    unsafe { p.as_mut() }.ok_or_else(|| format!("{what} is NULL"))
}

// ---------------------------------------------------------------------------------------------------------------
// Inquire platform and version

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    TYPES_PLATFORM.as_ptr() as *const c_char
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    VERSION.as_ptr() as *const c_char
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: Fmi2Component,
    logging_on: Fmi2Boolean,
    n_categories: usize,
    categories: *const Fmi2String,
) -> Fmi2Status {
    with_instance(c, "fmi2SetDebugLogging", Call::SetDebugLogging, |inst| {
        let names: Vec<String> = slice(categories, n_categories, "categories")?
            .iter()
            .map(|&p| c_str(p).ok_or("a category name is NULL"))
            .collect::<Result<_, _>>()?;
        inst.log.set_debug(logging_on != FMI2_FALSE, &names)?;
        Ok(Fmi2Status::Ok)
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Creation and destruction

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: Fmi2String,
    fmu_type: Fmi2Type,
    fmu_guid: Fmi2String,
    fmu_resource_location: Fmi2String,
    functions: *const Fmi2CallbackFunctions,
    _visible: Fmi2Boolean,
    logging_on: Fmi2Boolean,
) -> Fmi2Component {
    guarded(ptr::null_mut(), || {
        install_panic_hook();
        // Copy the callbacks: the importer need not keep its struct alive.
        let callbacks = functions.as_ref().copied();
        let name = c_str(instance_name);
        let shown = name.clone().unwrap_or_else(|| "?".into());
        let fail = |msg: String| {
            log_without_instance(
                callbacks.as_ref(),
                &shown,
                &format!("fmi2Instantiate: {msg}"),
            );
            ptr::null_mut()
        };
        let Some(name) = name else {
            return fail("instanceName is NULL".into());
        };
        if fmu_type != FMI2_CO_SIMULATION {
            let what = if fmu_type == FMI2_MODEL_EXCHANGE {
                "model exchange"
            } else {
                "an unknown FMU type"
            };
            return fail(format!(
                "{what} was requested; this FMU supports co-simulation only"
            ));
        }
        let Some(guid) = c_str(fmu_guid) else {
            return fail("fmuGUID is NULL".into());
        };
        let Some(location) = c_str(fmu_resource_location) else {
            return fail(
                "fmuResourceLocation is NULL; this FMU reads its model from resources/".into(),
            );
        };
        let spec = match resources::uri_to_path(&location).and_then(|dir| resources::load(&dir)) {
            Ok(s) => s,
            Err(e) => return fail(e),
        };
        if spec.guid != guid {
            return fail(format!(
                "GUID mismatch: modelDescription.xml gives {guid:?} but the resources were written for {:?}",
                spec.guid
            ));
        }
        let log = Logger::new(callbacks, &name, logging_on != FMI2_FALSE);
        match Instance::new(&spec, log) {
            Ok(inst) => register(inst),
            Err(e) => fail(e),
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: Fmi2Component) {
    guarded((), || {
        let mut reg = live();
        // Unknown, NULL or already freed: nothing to do (and nothing safe to touch).
        if let Some(i) = reg.iter().position(|&p| p == c as usize) {
            reg.swap_remove(i);
            drop(reg);
            drop(Box::from_raw(c as *mut Instance));
        }
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Initialisation, termination, reset

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: Fmi2Component,
    _tolerance_defined: Fmi2Boolean,
    _tolerance: Fmi2Real,
    start_time: Fmi2Real,
    stop_time_defined: Fmi2Boolean,
    stop_time: Fmi2Real,
) -> Fmi2Status {
    with_instance(c, "fmi2SetupExperiment", Call::SetupExperiment, |inst| {
        inst.setup_experiment(
            start_time,
            (stop_time_defined != FMI2_FALSE).then_some(stop_time),
        )?;
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: Fmi2Component) -> Fmi2Status {
    with_instance(
        c,
        "fmi2EnterInitializationMode",
        Call::EnterInitializationMode,
        |inst| {
            inst.state = State::InitializationMode;
            Ok(Fmi2Status::Ok)
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Fmi2Component) -> Fmi2Status {
    with_instance(
        c,
        "fmi2ExitInitializationMode",
        Call::ExitInitializationMode,
        |inst| {
            inst.state = State::StepComplete;
            Ok(Fmi2Status::Ok)
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: Fmi2Component) -> Fmi2Status {
    with_instance(c, "fmi2Terminate", Call::Terminate, |inst| {
        inst.state = State::Terminated;
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: Fmi2Component) -> Fmi2Status {
    with_instance(c, "fmi2Reset", Call::Reset, |inst| {
        inst.reset();
        Ok(Fmi2Status::Ok)
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Getting and setting variable values

#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    nvr: usize,
    value: *mut Fmi2Real,
) -> Fmi2Status {
    with_instance(c, "fmi2GetReal", Call::Get, |inst| {
        let vrs = slice(vr, nvr, "vr")?;
        let out = slice_mut(value, nvr, "value")?;
        for (o, &r) in out.iter_mut().zip(vrs) {
            *o = inst.get_real(r)?;
        }
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: Fmi2Component,
    vr: *const Fmi2ValueReference,
    nvr: usize,
    value: *const Fmi2Real,
) -> Fmi2Status {
    let call = unsafe { instance(c) }
        .map(|i| Call::set_for(i.state))
        .unwrap_or(Call::SetContinuousTime);
    with_instance(c, "fmi2SetReal", call, |inst| {
        let vrs = slice(vr, nvr, "vr")?;
        let vals = slice(value, nvr, "value")?;
        // Check everything first so a rejected call changes nothing.
        for (&r, &v) in vrs.iter().zip(vals) {
            inst.check_input(r, v)?;
        }
        for (&r, &v) in vrs.iter().zip(vals) {
            inst.set_real(r, v)?;
        }
        Ok(Fmi2Status::Ok)
    })
}

/// Integer, Boolean and String variables: this FMU has none, so any value reference is unknown.
fn no_variables_of(
    inst: &Instance,
    kind: &str,
    vr: &[Fmi2ValueReference],
) -> Result<Fmi2Status, String> {
    match vr.first() {
        None => Ok(Fmi2Status::Ok),
        Some(r) => Err(format!(
            "unknown {kind} value reference {r}: this {} has Real variables only",
            inst.kind.name()
        )),
    }
}

macro_rules! no_variables {
    ($get:ident, $set:ident, $t:ty, $kind:literal) => {
        #[no_mangle]
        pub unsafe extern "C" fn $get(
            c: Fmi2Component,
            vr: *const Fmi2ValueReference,
            nvr: usize,
            _value: *mut $t,
        ) -> Fmi2Status {
            with_instance(c, stringify!($get), Call::Get, |inst| {
                no_variables_of(inst, $kind, slice(vr, nvr, "vr")?)
            })
        }

        #[no_mangle]
        pub unsafe extern "C" fn $set(
            c: Fmi2Component,
            vr: *const Fmi2ValueReference,
            nvr: usize,
            _value: *const $t,
        ) -> Fmi2Status {
            let call = unsafe { instance(c) }
                .map(|i| Call::set_for(i.state))
                .unwrap_or(Call::SetContinuousTime);
            with_instance(c, stringify!($set), call, |inst| {
                no_variables_of(inst, $kind, slice(vr, nvr, "vr")?)
            })
        }
    };
}

no_variables!(fmi2GetInteger, fmi2SetInteger, Fmi2Integer, "Integer");
no_variables!(fmi2GetBoolean, fmi2SetBoolean, Fmi2Boolean, "Boolean");
no_variables!(fmi2GetString, fmi2SetString, Fmi2String, "String");

// ---------------------------------------------------------------------------------------------------------------
// FMU state: get, set, free, serialise

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: Fmi2Component, state: *mut Fmi2FmuState) -> Fmi2Status {
    with_instance(c, "fmi2GetFMUstate", Call::FmuState, |inst| {
        let slot = out_ptr(state, "FMUstate")?;
        let snap = inst.snapshot();
        *slot = inst.store(snap, *slot)?;
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: Fmi2Component, state: Fmi2FmuState) -> Fmi2Status {
    with_instance(c, "fmi2SetFMUstate", Call::FmuState, |inst| {
        let snap = inst.saved(state)?.clone();
        inst.restore(&snap)?;
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(
    c: Fmi2Component,
    state: *mut Fmi2FmuState,
) -> Fmi2Status {
    with_instance(c, "fmi2FreeFMUstate", Call::FmuState, |inst| {
        let slot = out_ptr(state, "FMUstate")?;
        if !slot.is_null() {
            inst.free_saved(*slot)?;
            *slot = ptr::null_mut();
        }
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: Fmi2Component,
    state: Fmi2FmuState,
    size: *mut usize,
) -> Fmi2Status {
    with_instance(c, "fmi2SerializedFMUstateSize", Call::FmuState, |inst| {
        *out_ptr(size, "size")? = inst.saved(state)?.serialized_size();
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: Fmi2Component,
    state: Fmi2FmuState,
    serialized: *mut Fmi2Byte,
    size: usize,
) -> Fmi2Status {
    with_instance(c, "fmi2SerializeFMUstate", Call::FmuState, |inst| {
        let bytes = inst.saved(state)?.serialize();
        if size < bytes.len() {
            return Err(format!(
                "buffer of {size} bytes is too small, {} needed",
                bytes.len()
            ));
        }
        let out = slice_mut(serialized as *mut u8, bytes.len(), "serializedState")?;
        out.copy_from_slice(&bytes);
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: Fmi2Component,
    serialized: *const Fmi2Byte,
    size: usize,
    state: *mut Fmi2FmuState,
) -> Fmi2Status {
    with_instance(c, "fmi2DeSerializeFMUstate", Call::FmuState, |inst| {
        let bytes = slice(serialized as *const u8, size, "serializedState")?;
        let slot = out_ptr(state, "FMUstate")?;
        let snap = inst.deserialize(bytes)?;
        *slot = inst.store(snap, *slot)?;
        Ok(Fmi2Status::Ok)
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Capabilities this FMU declares absent: they fail with a message saying so.

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: Fmi2Component,
    _unknown: *const Fmi2ValueReference,
    _n_unknown: usize,
    _known: *const Fmi2ValueReference,
    _n_known: usize,
    _dv_known: *const Fmi2Real,
    _dv_unknown: *mut Fmi2Real,
) -> Fmi2Status {
    with_instance(
        c,
        "fmi2GetDirectionalDerivative",
        Call::GetDirectionalDerivative,
        |_| Err("not supported (providesDirectionalDerivative=\"false\")".into()),
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: Fmi2Component,
    _vr: *const Fmi2ValueReference,
    _nvr: usize,
    _order: *const Fmi2Integer,
    _value: *const Fmi2Real,
) -> Fmi2Status {
    with_instance(
        c,
        "fmi2SetRealInputDerivatives",
        Call::SetRealInputDerivatives,
        |_| {
            Err(
                "not supported (canInterpolateInputs=\"false\": inputs are held over each step)"
                    .into(),
            )
        },
    )
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: Fmi2Component,
    _vr: *const Fmi2ValueReference,
    _nvr: usize,
    _order: *const Fmi2Integer,
    _value: *mut Fmi2Real,
) -> Fmi2Status {
    with_instance(
        c,
        "fmi2GetRealOutputDerivatives",
        Call::GetRealOutputDerivatives,
        |_| Err("not supported (maxOutputDerivativeOrder=\"0\")".into()),
    )
}

// ---------------------------------------------------------------------------------------------------------------
// Co-simulation stepping and status

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: Fmi2Component,
    current_communication_point: Fmi2Real,
    communication_step_size: Fmi2Real,
    _no_set_fmu_state_prior: Fmi2Boolean,
) -> Fmi2Status {
    with_instance(c, "fmi2DoStep", Call::DoStep, |inst| {
        inst.do_step(current_communication_point, communication_step_size)?;
        Ok(Fmi2Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: Fmi2Component) -> Fmi2Status {
    // fmi2DoStep never returns fmi2Pending, so there is never a step in progress: the state check refuses.
    with_instance(c, "fmi2CancelStep", Call::CancelStep, |_| {
        Err("no asynchronous step to cancel (canRunAsynchronuously=\"false\")".into())
    })
}

/// A status this FMU does not provide: the standard's answer is `fmi2Discard`.
fn discard(inst: &Instance, what: &str) -> Result<Fmi2Status, String> {
    inst.log.status(
        Fmi2Status::Discard,
        &format!("{what}: not provided (fmi2DoStep never returns fmi2Pending)"),
    );
    Ok(Fmi2Status::Discard)
}

/// A status kind and how an instance answers it.
type StatusAnswer<T> = (Fmi2StatusKind, fn(&Instance) -> T);

/// The `fmi2Get*Status` frame: the value of the one status kind `provided` answers for this value type (the
/// others, and `fmi2GetStatus`'s pending-step status, are `fmi2Discard`).
unsafe fn get_status<T>(
    c: Fmi2Component,
    name: &str,
    s: Fmi2StatusKind,
    value: *mut T,
    provided: Option<StatusAnswer<T>>,
) -> Fmi2Status {
    with_instance(c, name, Call::GetStatus, |inst| match provided {
        Some((kind, answer)) if s == kind => {
            *out_ptr(value, "value")? = answer(inst);
            Ok(Fmi2Status::Ok)
        }
        _ => discard(inst, &format!("{name}({s})")),
    })
}

/// The exported `fmi2Get*Status` functions, one per value type, each with the status kind it provides.
macro_rules! status_getters {
    ($($name:ident: $value:ty => $provided:expr;)*) => {$(
        #[no_mangle]
        pub unsafe extern "C" fn $name(c: Fmi2Component, s: Fmi2StatusKind, value: *mut $value) -> Fmi2Status {
            get_status(c, stringify!($name), s, value, $provided)
        }
    )*};
}

status_getters! {
    fmi2GetStatus: Fmi2Status => None;
    fmi2GetRealStatus: Fmi2Real => Some((FMI2_LAST_SUCCESSFUL_TIME, Instance::time));
    fmi2GetIntegerStatus: Fmi2Integer => None;
    // the slave never asks to end the simulation
    fmi2GetBooleanStatus: Fmi2Boolean => Some((FMI2_TERMINATED, |_| FMI2_FALSE));
    fmi2GetStringStatus: Fmi2String => None;
}

// ---------------------------------------------------------------------------------------------------------------
// Model exchange: not provided (modelDescription.xml has no ModelExchange element; fmi2Instantiate refuses the
// type), exported so that importers resolving every FMI 2.0 symbol at load time can load the library.

fn not_model_exchange(c: Fmi2Component, name: &str) -> Fmi2Status {
    with_instance(c, name, Call::ModelExchange, |_| {
        Err("a model-exchange function: this FMU is co-simulation only".into())
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterEventMode(c: Fmi2Component) -> Fmi2Status {
    not_model_exchange(c, "fmi2EnterEventMode")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2NewDiscreteStates(
    c: Fmi2Component,
    _event_info: *mut std::ffi::c_void,
) -> Fmi2Status {
    not_model_exchange(c, "fmi2NewDiscreteStates")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterContinuousTimeMode(c: Fmi2Component) -> Fmi2Status {
    not_model_exchange(c, "fmi2EnterContinuousTimeMode")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
    c: Fmi2Component,
    _no_set_fmu_state_prior: Fmi2Boolean,
    _enter_event_mode: *mut Fmi2Boolean,
    _terminate_simulation: *mut Fmi2Boolean,
) -> Fmi2Status {
    not_model_exchange(c, "fmi2CompletedIntegratorStep")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetTime(c: Fmi2Component, _time: Fmi2Real) -> Fmi2Status {
    not_model_exchange(c, "fmi2SetTime")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetContinuousStates(
    c: Fmi2Component,
    _x: *const Fmi2Real,
    _nx: usize,
) -> Fmi2Status {
    not_model_exchange(c, "fmi2SetContinuousStates")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDerivatives(
    c: Fmi2Component,
    _derivatives: *mut Fmi2Real,
    _nx: usize,
) -> Fmi2Status {
    not_model_exchange(c, "fmi2GetDerivatives")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetEventIndicators(
    c: Fmi2Component,
    _indicators: *mut Fmi2Real,
    _ni: usize,
) -> Fmi2Status {
    not_model_exchange(c, "fmi2GetEventIndicators")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetContinuousStates(
    c: Fmi2Component,
    _x: *mut Fmi2Real,
    _nx: usize,
) -> Fmi2Status {
    not_model_exchange(c, "fmi2GetContinuousStates")
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetNominalsOfContinuousStates(
    c: Fmi2Component,
    _x_nominal: *mut Fmi2Real,
    _nx: usize,
) -> Fmi2Status {
    not_model_exchange(c, "fmi2GetNominalsOfContinuousStates")
}

// ---------------------------------------------------------------------------------------------------------------

/// Panics are reported through the FMI logger by `with_instance`; keep the default hook from also printing to
/// the host's stderr. Not in unit tests, where the default hook shows failing assertions.
fn install_panic_hook() {
    #[cfg(not(test))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| std::panic::set_hook(Box::new(|_| {})));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_fmi2_error_and_the_error_state() {
        let spec = resources::parse(
            "quadfmu 2\nkind plant\nguid g\ntime discrete\ndt 0.001\nstates 0\ninputs 2\na\nb\nc\nd 1 0\n",
        )
        .unwrap();
        let c = register(Instance::new(&spec, Logger::new(None, "p", false)).unwrap());
        let status = with_instance(
            c,
            "fmi2Test",
            Call::Reset,
            |_| -> Result<Fmi2Status, String> { panic!("boom") },
        );
        assert_eq!(status, Fmi2Status::Error);
        assert_eq!(unsafe { instance(c) }.unwrap().state, State::Error);
        assert_eq!(unsafe { fmi2Reset(c) }, Fmi2Status::Ok);
        unsafe { fmi2FreeInstance(c) };
    }
}
