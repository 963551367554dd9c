//! Native timing of `Controller::step` (no cargo-bench harness):
//! `cargo run --release -p quadcore --example bench_controller`.
//! The controller is the paper's reduced 6th-order pitch controller, Tustin-discretised at 1 kHz (matrices below
//! from `control.c2d(control.ss(quadhinf.paper.reduced_controller("pitch")), 1e-3, "tustin")` would do as well;
//! here it is built from its discrete poles/zeros to stay self-contained).

use quadcore::linalg::C64;
use quadcore::runtime::{Controller, Controller32, ControllerT, Real};
use std::hint::black_box;
use std::time::Instant;

fn tustin(s: C64, dt: f64) -> C64 {
    (C64::new(1.0, 0.0) + s * (dt / 2.0)) / (C64::new(1.0, 0.0) - s * (dt / 2.0))
}

/// ns per `step` over `n` steps of a square-wave measurement, and the sum of the outputs (keeps the work alive).
fn ns_per_step<F: Real>(k: &mut ControllerT<F>, n: usize) -> (f64, f64) {
    let (r, hi, lo) = (F::from_f64(1.0), F::from_f64(0.1), F::from_f64(-0.1));
    let t0 = Instant::now();
    let mut acc = F::default();
    for i in 0..n {
        let y = if i & 1024 == 0 { hi } else { lo };
        acc = acc + k.step(black_box(r), black_box(y));
    }
    (t0.elapsed().as_secs_f64() * 1e9 / n as f64, acc.to_f64())
}

fn main() {
    let dt = 1e-3;
    let cs = |re: f64, im: f64| C64::new(re, im);
    // Printed reduced pitch controller (section 4.1).
    let zeros_s = [
        cs(-461.5, 0.0),
        cs(-45.87, 0.0),
        cs(-5.903, 0.0),
        cs(-4.918, 19.08),
        cs(-4.918, -19.08),
    ];
    let poles_s = [
        cs(-1.673e4, 0.0),
        cs(-1000.0, 0.0),
        cs(-25.13, 0.0),
        cs(-0.001, 0.0),
        cs(-39.83, 44.6),
        cs(-39.83, -44.6),
    ];
    let mut zeros: Vec<C64> = zeros_s.iter().map(|s| tustin(*s, dt)).collect();
    zeros.push(cs(-1.0, 0.0)); // the zero at infinity maps to z = -1
    let poles: Vec<C64> = poles_s.iter().map(|s| tustin(*s, dt)).collect();
    let mut k = Controller::from_zpk(
        &zeros,
        &poles,
        3.3227e5 * 1e-3,
        dt,
        f64::NEG_INFINITY,
        f64::INFINITY,
    )
    .unwrap();
    let mut k32: Controller32 = k.cast();
    let n = 20_000_000usize;
    let (ns64, acc) = ns_per_step(&mut k, n);
    let (ns32, acc32) = ns_per_step(&mut k32, n);
    println!(
        "Controller::step, order {}: f64 {ns64:.1} ns/step, f32 {ns32:.1} ns/step (target <= 30 ns) [{:.3e} {:.3e}]",
        k.order(),
        acc,
        acc32
    );
}
