//! The exported FMI functions called the way an importer calls them (no logger: Rust cannot define the
//! C-variadic callback; the Python tests check the messages).

use quadcore::lti::{StateSpace, TimeBase};
use quadcore::runtime::Controller;
use quadfmu::exports::*;
use quadfmu::fmi2_types::*;
use std::ffi::CString;
use std::path::PathBuf;
use std::ptr;

const GUID: &str = "{quadfmu-test}";
// x+ = 0.5 x + e, u = 2 x + 0.5 e, limited to [-10, 10]
const CONTROLLER: &str =
    "quadfmu 2\nkind controller\nguid {quadfmu-test}\ntime discrete\ndt 0.001\nstates 1\ninputs 1\n\
    a 0.5\nb 1\nc 2\nd 0.5\nu_min -10\nu_max 10\n";
const PLANT: &str =
    "quadfmu 2\nkind plant\nguid {quadfmu-test}\ntime discrete\ndt 0.001\nstates 1\ninputs 2\n\
    a 0.5\nb 1 1\nc 1\nd 0 0\n";

/// A resources directory (with a space in its path) holding `model`, and its percent-encoded file URI.
fn resources(tag: &str, model: &str) -> (PathBuf, CString) {
    let dir = std::env::temp_dir()
        .join(format!("quadfmu test {tag} {}", std::process::id()))
        .join("resources");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("model.txt"), model).unwrap();
    let uri = format!("file://{}", dir.display()).replace(' ', "%20");
    (dir, CString::new(uri).unwrap())
}

fn instantiate(uri: &CString, guid: &str) -> Fmi2Component {
    let name = CString::new("test").unwrap();
    let guid = CString::new(guid).unwrap();
    unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            FMI2_CO_SIMULATION,
            guid.as_ptr(),
            uri.as_ptr(),
            ptr::null(),
            0,
            0,
        )
    }
}

/// An instance of `model` (resources tagged `tag`), initialised: the resources' directory, URI and the instance.
fn started(tag: &str, model: &str) -> (PathBuf, CString, Fmi2Component) {
    let (dir, uri) = resources(tag, model);
    let c = instantiate(&uri, GUID);
    init(c);
    (dir, uri, c)
}

fn init(c: Fmi2Component) {
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), Fmi2Status::Ok);
        assert_eq!(fmi2EnterInitializationMode(c), Fmi2Status::Ok);
        assert_eq!(fmi2ExitInitializationMode(c), Fmi2Status::Ok);
    }
}

fn set(c: Fmi2Component, vr: &[u32], v: &[f64]) -> Fmi2Status {
    unsafe { fmi2SetReal(c, vr.as_ptr(), vr.len(), v.as_ptr()) }
}

fn get(c: Fmi2Component, vr: u32) -> f64 {
    let mut out = f64::NAN;
    assert_eq!(unsafe { fmi2GetReal(c, &vr, 1, &mut out) }, Fmi2Status::Ok);
    out
}

#[test]
fn controller_lifecycle_and_values() {
    let (_d, uri) = resources("lifecycle", CONTROLLER);
    let c = instantiate(&uri, GUID);
    assert!(!c.is_null());
    init(c);
    assert_eq!(set(c, &[0, 1], &[1.0, 0.25]), Fmi2Status::Ok); // e = 0.75
    assert_eq!(get(c, 2), 0.375);
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), Fmi2Status::Ok);
        assert!((get(c, 2) - 1.875).abs() < 1e-15); // 2 * 0.75 + 0.375
        let mut t = 0.0;
        assert_eq!(
            fmi2GetRealStatus(c, FMI2_LAST_SUCCESSFUL_TIME, &mut t),
            Fmi2Status::Ok
        );
        assert_eq!(t, 1e-3);
        let mut term = 1;
        assert_eq!(
            fmi2GetBooleanStatus(c, FMI2_TERMINATED, &mut term),
            Fmi2Status::Ok
        );
        assert_eq!(term, FMI2_FALSE);
        let mut st = Fmi2Status::Ok;
        assert_eq!(
            fmi2GetStatus(c, FMI2_DO_STEP_STATUS, &mut st),
            Fmi2Status::Discard
        );
        assert_eq!(fmi2Terminate(c), Fmi2Status::Ok);
        assert_eq!(fmi2Reset(c), Fmi2Status::Ok);
        init(c);
        assert_eq!(get(c, 0), 0.0); // inputs back at their start values
        fmi2FreeInstance(c);
    }
}

#[test]
fn the_state_machine_refuses_out_of_order_calls() {
    let (_d, uri) = resources("fsm", CONTROLLER);
    let c = instantiate(&uri, GUID);
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), Fmi2Status::Error); // before initialisation
        assert_eq!(fmi2ExitInitializationMode(c), Fmi2Status::Error); // now in the error state
        assert_eq!(fmi2Reset(c), Fmi2Status::Ok);
        init(c);
        assert_eq!(
            fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0),
            Fmi2Status::Error
        );
        assert_eq!(fmi2Reset(c), Fmi2Status::Ok);
        init(c);
        assert_eq!(fmi2Terminate(c), Fmi2Status::Ok);
        assert_eq!(set(c, &[0], &[1.0]), Fmi2Status::Error);
        assert_eq!(fmi2CancelStep(c), Fmi2Status::Error);
        fmi2FreeInstance(c);
        fmi2FreeInstance(c); // already freed: ignored
        fmi2FreeInstance(ptr::null_mut());
        assert_eq!(fmi2Reset(c), Fmi2Status::Error); // stale handle refused
    }
}

#[test]
fn rejected_inputs_change_nothing() {
    let (_d, _, c) = started("inputs", PLANT);
    assert_eq!(set(c, &[0, 1], &[0.5, 0.25]), Fmi2Status::Ok);
    assert_eq!(set(c, &[0, 1], &[1.0, f64::NAN]), Fmi2Status::Error);
    assert_eq!((get(c, 0), get(c, 1)), (0.5, 0.25));
    unsafe { fmi2Reset(c) };
    init(c);
    assert_eq!(set(c, &[2], &[1.0]), Fmi2Status::Error); // the output
    unsafe { fmi2Reset(c) };
    init(c);
    assert_eq!(set(c, &[7], &[1.0]), Fmi2Status::Error);
    unsafe { fmi2Reset(c) };
    init(c);
    let vr = 0u32;
    let mut i = 0;
    assert_eq!(
        unsafe { fmi2GetInteger(c, &vr, 1, &mut i) },
        Fmi2Status::Error
    );
    assert_eq!(unsafe { fmi2GetInteger(c, &vr, 0, &mut i) }, Fmi2Status::Ok);
    unsafe { fmi2FreeInstance(c) };
}

/// Continuous x' = -2 x + u + d, y = x.
const CONTINUOUS_PLANT: &str =
    "quadfmu 2\nkind plant\nguid {quadfmu-test}\ntime continuous\nstates 1\n\
    inputs 2\na -2\nb 1 1\nc 1\nd 0 0\n";
const DT: f64 = 1e-3;

/// Inputs as a function of time: piecewise constant with jumps at 3.25 ms, 5.05 ms (between ticks) and 7 ms.
fn inputs(t: f64) -> [f64; 2] {
    let r = if t < 5.05e-3 { 1.0 } else { -0.5 };
    let y = if t < 3.25e-3 {
        0.0
    } else if t < 7e-3 {
        0.3
    } else {
        0.1
    };
    [r, y]
}

/// Communication points t_0 = 0 < t_1 < ... built from the step lengths.
fn points(steps: &[f64]) -> Vec<f64> {
    let mut t = vec![0.0];
    for h in steps {
        t.push(t.last().unwrap() + h);
    }
    t
}

/// Set `inputs(t_k)` and read the output at every point, stepping to the next; outputs at t_0 .. t_n.
fn drive(c: Fmi2Component, points: &[f64]) -> Vec<f64> {
    let mut out = Vec::new();
    for (k, &t) in points.iter().enumerate() {
        assert_eq!(set(c, &[0, 1], &inputs(t)), Fmi2Status::Ok);
        out.push(get(c, 2));
        if let Some(&next) = points.get(k + 1) {
            assert_eq!(
                unsafe { fmi2DoStep(c, t, next - t, 1) },
                Fmi2Status::Ok,
                "step at {t}"
            );
        }
    }
    out
}

/// The runtime controller ticking every ms on the inputs the master held at each tick, read at the points: the
/// output at t_k is that of the last tick at or before t_k.
fn runtime_reference(points: &[f64]) -> Vec<f64> {
    let k = StateSpace::siso("K", &[0.5], &[1.0], &[2.0], 0.5, TimeBase::Discrete(DT)).unwrap();
    let mut ctrl = Controller::from_model(&k, -10.0, 10.0).unwrap();
    let tick_of = |t: f64| (t / DT + 1e-6).floor() as usize;
    let u: Vec<f64> = (0..=tick_of(*points.last().unwrap()))
        .map(|j| {
            let held_from = points
                .iter()
                .rev()
                .find(|&&t| t <= j as f64 * DT + 1e-12)
                .unwrap();
            let [r, y] = inputs(*held_from);
            ctrl.step(r, y)
        })
        .collect();
    points.iter().map(|&t| u[tick_of(t)]).collect()
}

fn controller_matches_the_runtime(tag: &str, steps: &[f64], stop: f64) {
    let (_d, uri) = resources(tag, CONTROLLER);
    let c = instantiate(&uri, GUID);
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 1, stop), Fmi2Status::Ok);
        fmi2EnterInitializationMode(c);
        fmi2ExitInitializationMode(c);
    }
    let pts = points(steps);
    let got = drive(c, &pts);
    let want = runtime_reference(&pts);
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!(
            (g - w).abs() < 1e-14,
            "{tag}: at t = {} got {g}, want {w}",
            pts[k]
        );
    }
    unsafe { fmi2FreeInstance(c) };
}

#[test]
fn the_controller_takes_any_step_and_matches_the_runtime() {
    // a shortened last step to hit stopTime 10.5 ms
    let mut short = vec![DT; 10];
    short.push(0.0105 - 0.01);
    controller_matches_the_runtime("short", &short, 0.0105);
    // 10-tick steps
    controller_matches_the_runtime("ten", &[10.0 * DT; 3], 0.03);
    // 1.5-tick steps (the inputs set mid-tick wait for the next tick)
    controller_matches_the_runtime("one-and-half", &[1.5 * DT; 8], 0.012);
    // a master shortening steps to hit the input events at 3.25 and 5.05 ms, with rounding in the points
    controller_matches_the_runtime(
        "events",
        &[
            DT,
            DT,
            DT,
            0.25e-3,
            0.75e-3,
            DT,
            0.05e-3,
            0.95e-3,
            DT,
            DT,
            0.1 - 0.097,
        ],
        1.0,
    );
}

#[test]
fn between_ticks_the_controller_holds_its_output() {
    let (_d, _, c) = started("hold", CONTROLLER);
    set(c, &[0, 1], &[1.0, 0.0]);
    unsafe {
        assert_eq!(fmi2DoStep(c, 0.0, 0.4e-3, 1), Fmi2Status::Ok);
        let held = get(c, 2);
        assert_eq!(held, 0.5); // u_0 = 0.5 e_0 (x_0 = 0)
        set(c, &[0, 1], &[3.0, 0.0]); // mid-tick: sampled by tick 1, the output stays
        assert_eq!(get(c, 2), held);
        assert_eq!(fmi2DoStep(c, 0.4e-3, 0.6e-3, 1), Fmi2Status::Ok); // to the tick at 1 ms, not run yet
        assert_eq!(get(c, 2), 2.0 * 1.0 + 0.5 * 3.0); // x_1 = e_0; feedthrough of the inputs held at the tick
        set(c, &[0, 1], &[2.0, 0.0]);
        assert_eq!(get(c, 2), 2.0 + 0.5 * 2.0); // at a tick, inputs set now count
        fmi2FreeInstance(c);
    }
}

#[test]
fn the_continuous_plant_is_exact_over_any_step() {
    let (_d, uri) = resources("continuous", CONTINUOUS_PLANT);
    for (tag, steps) in [
        ("short", {
            let mut s = vec![DT; 10];
            s.push(0.0105 - 0.01);
            s
        }),
        ("ten", vec![10.0 * DT; 3]),
        ("one-and-half", vec![1.5 * DT; 8]),
        (
            "events",
            vec![DT, DT, DT, 0.25e-3, 0.75e-3, DT, 0.05e-3, 0.95e-3],
        ),
    ] {
        let c = instantiate(&uri, GUID);
        init(c);
        let pts = points(&steps);
        let got = drive(c, &pts);
        let mut x = 0.0f64;
        for k in 0..pts.len() {
            assert!(
                (got[k] - x).abs() < 1e-15,
                "{tag}: at t = {} got {}, want {x}",
                pts[k],
                got[k]
            );
            if k + 1 < pts.len() {
                let (h, [u, d]) = (pts[k + 1] - pts[k], inputs(pts[k]));
                x = (-2.0 * h).exp() * x + (1.0 - (-2.0 * h).exp()) / 2.0 * (u + d);
            }
        }
        unsafe { fmi2FreeInstance(c) };
    }
}

#[test]
fn multi_tick_steps_equal_single_ones_and_points_must_match() {
    let (_d, uri) = resources("ticks", PLANT);
    let (a, b) = (instantiate(&uri, GUID), instantiate(&uri, GUID));
    init(a);
    init(b);
    set(a, &[0, 1], &[1.0, 0.5]);
    set(b, &[0, 1], &[1.0, 0.5]);
    unsafe {
        // 0.1 - 0.097 is 3 ms up to rounding
        assert_eq!(fmi2DoStep(a, 0.0, 0.1 - 0.097, 1), Fmi2Status::Ok);
        for k in 0..3 {
            assert_eq!(fmi2DoStep(b, k as f64 * 1e-3, 1e-3, 1), Fmi2Status::Ok);
        }
        assert_eq!(get(a, 2), get(b, 2));
        assert_eq!(get(a, 2), 1.5 * (1.0 + 0.5 + 0.25)); // x3 = (u + d)(1 + 0.5 + 0.25)
        assert_eq!(fmi2DoStep(a, 0.002, 1e-3, 1), Fmi2Status::Error); // wrong communication point
        assert_eq!(fmi2Reset(a), Fmi2Status::Ok);
        init(a);
        assert_eq!(fmi2DoStep(a, 0.0, 0.0, 1), Fmi2Status::Error); // not a positive step
        fmi2FreeInstance(a);
        fmi2FreeInstance(b);
    }
}

#[test]
fn fmu_state_round_trips_through_serialisation() {
    let (_d, uri, c) = started("state", CONTROLLER);
    set(c, &[0, 1], &[1.0, 0.0]);
    unsafe {
        // saved mid-tick, where the output is the held one
        fmi2DoStep(c, 0.0, 1.5e-3, 1);
        set(c, &[0, 1], &[2.0, 0.5]);
        fmi2DoStep(c, 1.5e-3, 0.5e-3, 1);
        fmi2DoStep(c, 2e-3, 0.5e-3, 1);
        let mut s: Fmi2FmuState = ptr::null_mut();
        assert_eq!(fmi2GetFMUstate(c, &mut s), Fmi2Status::Ok);
        let mut size = 0;
        assert_eq!(fmi2SerializedFMUstateSize(c, s, &mut size), Fmi2Status::Ok);
        let mut buf = vec![0 as Fmi2Byte; size];
        assert_eq!(
            fmi2SerializeFMUstate(c, s, buf.as_mut_ptr(), size - 1),
            Fmi2Status::Error
        );
        fmi2Reset(c);
        assert_eq!(
            fmi2SerializeFMUstate(c, s, buf.as_mut_ptr(), size),
            Fmi2Status::Ok
        );
        fmi2DoStep(c, 2.5e-3, 1e-3, 1); // refused: after Reset the instance is not initialised
        fmi2Reset(c);
        let u_saved = {
            assert_eq!(fmi2SetFMUstate(c, s), Fmi2Status::Ok);
            get(c, 2)
        };
        assert_eq!(fmi2DoStep(c, 2.5e-3, 1e-3, 1), Fmi2Status::Ok); // back at 2.5 ms, step complete
        let u_next = get(c, 2);

        let d = instantiate(&uri, GUID);
        let mut s2: Fmi2FmuState = ptr::null_mut();
        assert_eq!(
            fmi2DeSerializeFMUstate(d, buf.as_ptr(), size, &mut s2),
            Fmi2Status::Ok
        );
        assert_eq!(fmi2SetFMUstate(d, s2), Fmi2Status::Ok);
        assert_eq!(get(d, 2), u_saved);
        assert_eq!(fmi2DoStep(d, 2.5e-3, 1e-3, 1), Fmi2Status::Ok);
        assert_eq!(get(d, 2), u_next);
        // a state of instance c is not a state of instance d
        assert_eq!(fmi2SetFMUstate(d, s), Fmi2Status::Error);
        assert_eq!(fmi2FreeFMUstate(c, &mut s), Fmi2Status::Ok);
        assert!(s.is_null());
        fmi2FreeInstance(c);
        fmi2FreeInstance(d); // frees s2, never freed by the "importer"
    }
}

#[test]
fn instantiation_checks_guid_type_and_resources() {
    let (dir, uri) = resources("guid", CONTROLLER);
    assert!(instantiate(&uri, "{other}").is_null());
    let name = CString::new("x").unwrap();
    let guid = CString::new(GUID).unwrap();
    let me = unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            FMI2_MODEL_EXCHANGE,
            guid.as_ptr(),
            uri.as_ptr(),
            ptr::null(),
            0,
            0,
        )
    };
    assert!(me.is_null());
    let bad = unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            7,
            guid.as_ptr(),
            uri.as_ptr(),
            ptr::null(),
            0,
            0,
        )
    };
    assert!(bad.is_null());
    std::fs::write(
        dir.join("model.txt"),
        CONTROLLER.replace("states 1", "states 2"),
    )
    .unwrap();
    assert!(instantiate(&uri, GUID).is_null());
    std::fs::remove_file(dir.join("model.txt")).unwrap();
    assert!(instantiate(&uri, GUID).is_null());
}

#[test]
fn model_exchange_functions_are_exported_and_refuse() {
    let (_d, _, c) = started("me", PLANT);
    let mut x = [0.0; 1];
    unsafe {
        assert_eq!(fmi2SetTime(c, 0.0), Fmi2Status::Error);
        assert_eq!(fmi2Reset(c), Fmi2Status::Ok);
        init(c);
        assert_eq!(fmi2GetDerivatives(c, x.as_mut_ptr(), 1), Fmi2Status::Error);
        assert_eq!(fmi2EnterEventMode(ptr::null_mut()), Fmi2Status::Error);
        fmi2FreeInstance(c);
    }
}
