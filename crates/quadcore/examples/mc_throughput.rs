//! Per-core throughput of the linear Monte-Carlo kernel on the paper's pitch loop (G0, W, reduced 6th-order
//! H-inf controller, Tustin at 1 kHz), without Python: `cargo run --release -p quadcore --example mc_throughput`.
//! The full benchmark with the python-control ratio is `bench/bench_monte_carlo.py`.

use quadcore::lti::{StateSpace, TimeBase};
use quadcore::runtime::Controller;
use quadcore::sim::monte_carlo::{Campaign, LinearMc, RunMetrics, Scenario};
use quadcore::sim::uncertainty_sampling::DeltaSampler;
use std::time::Instant;

#[rustfmt::skip]
const K_A: [f64; 36] = [
    -0.8648947728678734, -0.1320216056826736, -0.012834991278129681, 0.006463558182081143, 0.001015961279030649,
    1.0158966447870312e-06, 0.6755261356606338, 0.33989197158663204, -0.06417495639064844, 0.03231779091040576,
    0.005079806395153179, 5.0794832244822704e-06, 0.3377630678303171, 0.6699459857933164, 0.9679125218046757,
    0.01615889545520281, 0.0025399031975763616, 2.53974161241735e-06, -0.016888153391515857, -0.033497299289665834,
    -0.0983956260902338, 0.9991920552272398, -0.00012699515987881426, -1.2698708062346649e-07,
    -0.0008444076695757928, -0.0016748649644832913, -0.00491978130451169, 0.09995960276136198, 0.999993650242006,
    -6.349354044939979e-09, -4.2220383478789665e-07, -8.374324822416461e-07, -2.4598906522558462e-06,
    4.9979801380681016e-05, 0.0009999968251210034, 0.9999999999968253,
];
const K_B: [f64; 6] = [
    0.006755261356606334,
    0.033776306783031666,
    0.016888153391515844,
    -0.0008444076695757925,
    -4.222038347878962e-05,
    -2.1110191739394822e-08,
];
const K_C: [f64; 6] = [
    284.84175784681776,
    -99.56232650357589,
    -17.130319152993387,
    11.742606121016353,
    1.7886967241232643,
    -1.6092754192264382,
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let g = StateSpace::siso(
        "G",
        &[
            -15.493, 44.477476, -20.976192, -10.0, 0.0, 0.0, 0.0, -10.0, 0.0,
        ],
        &[-1.0, 0.0, 0.0],
        &[0.0, 0.0, -15.474],
        0.0,
        TimeBase::Continuous,
    )?;
    let w = StateSpace::siso(
        "W",
        &[-24779.678, 239.72406, -1000.0, 0.0],
        &[10000.0, 0.0],
        &[-4111.9593876, 39.77457437519992],
        1659.6,
        TimeBase::Continuous,
    )?;
    let k_model = StateSpace::siso(
        "K",
        &K_A,
        &K_B,
        &K_C,
        14.242087892340885,
        TimeBase::Discrete(1e-3),
    )?;
    let k = Controller::from_model(&k_model, f64::NEG_INFINITY, f64::INFINITY)?;
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(20_000);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    for check_poles in [false, true] {
        let sc = Scenario {
            check_poles,
            seed: 1,
            ..Default::default()
        };
        let mc = LinearMc::new(g.clone(), w.clone(), &k, sc, DeltaSampler::default(), false)?;
        let mut out = vec![RunMetrics::default(); n];
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            let t0 = Instant::now();
            pool.install(|| mc.run_batch(0, &mut out));
            best = best.min(t0.elapsed().as_secs_f64());
        }
        let stable = out.iter().filter(|m| m.stable).count();
        println!(
            "check_poles={check_poles}: {:.1} us/run on one core ({:.0} runs/s/core), stable {stable}/{n}",
            best / n as f64 * 1e6,
            n as f64 / best
        );
    }
    Ok(())
}
