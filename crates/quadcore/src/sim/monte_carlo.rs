//! Monte-Carlo runs of the closed loop: the discrete controller against (a) the uncertain linear plant
//! G0 (1 + W Delta), exactly discretised, or (b) the nonlinear attitude simulator with randomised airframes.
//!
//! Every run i draws from its own random sub-stream `Rng::substream(seed, i)`, so results are identical for a seed
//! whatever the number of threads or the sharding of the runs (the Dask backend runs index ranges).
//!
//! Scenario of each run (sample time dt, horizon T):
//! - reference: a step of amplitude `step` at t = 0 (unit step for the linear loop);
//! - disturbance: an output disturbance step of amplitude `disturbance` added to the plant output from
//!   t = `disturbance_time` (default T/2; none when 0); the step metrics are then taken on [0, t_d), otherwise on
//!   the whole horizon;
//! - sensor noise: uniform in [-noise, noise], added to the measurement the controller sees (metrics use the
//!   noise-free output);
//! - actuator limits (optional): the controller output is clipped (with its anti-windup) and so is the plant input.
//!
//! Per-run metrics, accumulated while stepping: overshoot (percent of the step), 2 % settling time (s, infinite
//! when not settled inside the window), IAE = int |r - y| dt over the horizon, peak |u|, peak |y - r| after the
//! disturbance, and a stability flag (linear loop: closed-loop spectral radius < 1 (unless `check_poles` is off)
//! and a bounded trajectory;
//! nonlinear: no divergence and |angle| < `blowup`). An unstable run has NaN metrics and `stable = false`.

use crate::error::{invalid, try_filled, try_with_capacity, QuadError, Result};
use crate::lti::{zoh, StateSpace, TimeBase};
use crate::runtime::Controller;
use crate::sim::airframe::{Airframe, Axis};
use crate::sim::flight::FlightSim;
use crate::sim::rng::Rng;
use crate::sim::stability::is_schur_stable;
use crate::sim::uncertainty_sampling::{Delta, DeltaSampler};
use rayon::prelude::*;

mod lanes;
use lanes::LANES;

/// Scenario settings shared by the linear and nonlinear runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Horizon T (s).
    pub horizon: f64,
    /// Sample time (s); must equal the controller's.
    pub dt: f64,
    /// Reference step amplitude (1 for the linear loop; rad for the nonlinear one).
    pub step: f64,
    /// Output disturbance step (same unit as the output) from `disturbance_time`.
    pub disturbance: f64,
    /// Start of the disturbance (s); None: T/2.
    pub disturbance_time: Option<f64>,
    /// Half-width of the uniform sensor noise.
    pub noise: f64,
    pub seed: u64,
    /// Actuator limits on u (None: unlimited).
    pub u_limits: Option<(f64, f64)>,
    /// A run whose |output| exceeds this is stopped and flagged unstable.
    pub blowup: f64,
    /// Linear loop: also require the closed-loop spectral radius < 1 (a power certificate, exact eigenvalues
    /// when it does not decide; see `sim::stability`);
    /// without it only the trajectory's boundedness flags instability.
    pub check_poles: bool,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            horizon: 2.0,
            dt: 1e-3,
            step: 1.0,
            disturbance: 0.1,
            disturbance_time: None,
            noise: 0.02,
            seed: 0,
            u_limits: None,
            blowup: 1e6,
            check_poles: true,
        }
    }
}

impl Scenario {
    fn validate(&self, controller_dt: f64) -> Result<usize> {
        let fin = |name: &str, v: f64| -> Result<()> {
            if v.is_finite() {
                Ok(())
            } else {
                invalid(format!("{name} must be finite, got {v}"))
            }
        };
        fin("horizon", self.horizon)?;
        fin("dt", self.dt)?;
        fin("step", self.step)?;
        fin("disturbance", self.disturbance)?;
        fin("noise", self.noise)?;
        if self.dt <= 0.0 {
            return invalid(format!("dt must be positive, got {}", self.dt));
        }
        if (self.dt - controller_dt).abs() > 1e-9 * self.dt {
            return invalid(format!(
                "dt ({}) does not match the controller's sample time ({controller_dt})",
                self.dt
            ));
        }
        if let Some(td) = self.disturbance_time {
            if !(td.is_finite() && td > 0.0 && td < self.horizon) {
                return invalid(format!(
                    "disturbance_time must lie inside (0, horizon), got {td}"
                ));
            }
        }
        if self.step == 0.0 {
            return invalid("step must be non-zero");
        }
        if self.noise < 0.0 {
            return invalid(format!("noise must be non-negative, got {}", self.noise));
        }
        if self.blowup.is_nan() || self.blowup <= 0.0 {
            return invalid(format!("blowup must be positive, got {}", self.blowup));
        }
        if let Some((lo, hi)) = self.u_limits {
            if lo.is_nan() || hi.is_nan() || lo >= hi {
                return invalid(format!(
                    "u_limits must be (lo, hi) with lo < hi, got ({lo}, {hi})"
                ));
            }
        }
        let n = (self.horizon / self.dt).round();
        if !(2.0..=1e9).contains(&n) {
            return invalid(format!(
                "horizon must span at least 2 samples, got {} s",
                self.horizon
            ));
        }
        Ok(n as usize)
    }

    /// Index of the first sample of the disturbance (n when there is none).
    fn k_dist(&self, n: usize) -> usize {
        match (self.disturbance == 0.0, self.disturbance_time) {
            (true, _) => n,
            (false, None) => (n / 2).max(1),
            (false, Some(td)) => ((td / self.dt).round() as usize).clamp(1, n),
        }
    }
}

/// A reset copy of `k` whose output limits are the scenario's actuator limits (unlimited when none), so that its
/// anti-windup sees the limits the plant input is clipped to.
fn with_actuator_limits(k: &Controller, sc: &Scenario) -> Result<Controller> {
    let (lo, hi) = sc.u_limits.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    let mut kk = k.clone();
    kk.set_limits(lo, hi)?;
    kk.reset();
    Ok(kk)
}

/// Metrics of one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunMetrics {
    pub overshoot: f64,
    pub settling_time: f64,
    pub iae: f64,
    pub u_peak: f64,
    pub disturbance_peak: f64,
    pub stable: bool,
    pub delta: Delta,
}

impl Default for RunMetrics {
    fn default() -> Self {
        Self {
            overshoot: f64::NAN,
            settling_time: f64::NAN,
            iae: f64::NAN,
            u_peak: f64::NAN,
            disturbance_peak: f64::NAN,
            stable: false,
            delta: Delta::ZERO,
        }
    }
}

/// Signals of one kept run (t = k dt).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    pub r: Vec<f64>,
    pub y: Vec<f64>,
    pub u: Vec<f64>,
}

impl Trace {
    /// An empty trace with room for `steps` samples, or an error when that memory cannot be had.
    pub fn with_steps(steps: usize) -> Result<Self> {
        Ok(Self {
            r: try_with_capacity("a kept trace", steps)?,
            y: try_with_capacity("a kept trace", steps)?,
            u: try_with_capacity("a kept trace", steps)?,
        })
    }

    /// Empties the trace, keeping its allocation.
    pub fn clear(&mut self) {
        self.r.clear();
        self.y.clear();
        self.u.clear();
    }
}

/// Running metrics of one run.
struct Acc {
    step: f64,
    dt: f64,
    k_dist: usize,
    ymax_rel: f64,
    last_out: Option<usize>,
    iae: f64,
    u_peak: f64,
    d_peak: f64,
}

impl Acc {
    fn new(sc: &Scenario, k_dist: usize) -> Self {
        Self {
            step: sc.step,
            dt: sc.dt,
            k_dist,
            ymax_rel: f64::NEG_INFINITY,
            last_out: None,
            iae: 0.0,
            u_peak: 0.0,
            d_peak: 0.0,
        }
    }

    #[inline(always)]
    fn push(&mut self, k: usize, y: f64, u: f64) {
        let rel = y / self.step; // output in units of the step
        let err = (1.0 - rel).abs();
        if k < self.k_dist {
            self.ymax_rel = self.ymax_rel.max(rel);
            if err > 0.02 {
                self.last_out = Some(k);
            }
        } else {
            self.d_peak = self.d_peak.max(err * self.step.abs());
        }
        self.iae += err * self.step.abs() * self.dt;
        self.u_peak = self.u_peak.max(u.abs());
    }

    fn finish(&self, delta: Delta) -> RunMetrics {
        let settling = match self.last_out {
            None => 0.0,
            Some(k) if k + 1 >= self.k_dist => f64::INFINITY,
            Some(k) => (k + 1) as f64 * self.dt,
        };
        RunMetrics {
            overshoot: ((self.ymax_rel - 1.0) * 100.0).max(0.0),
            settling_time: settling,
            iae: self.iae,
            u_peak: self.u_peak,
            disturbance_peak: self.d_peak,
            stable: true,
            delta,
        }
    }
}

#[inline(always)]
fn clip(u: f64, lim: Option<(f64, f64)>) -> f64 {
    match lim {
        Some((lo, hi)) => u.clamp(lo, hi),
        None => u,
    }
}

/// A run ready to step: its random stream (after the Delta draw), Delta and discrete plant.
struct Prepared {
    rng: Rng,
    delta: Delta,
    phi: Vec<f64>,
    gam: Vec<f64>,
    c: Vec<f64>,
}

/// Largest supported perturbed-plant order (G0 + W + Delta states).
pub const MAX_PLANT_ORDER: usize = 24;

/// The linear Monte-Carlo: n runs of the controller against G0 (1 + W Delta).
#[derive(Clone, Debug)]
pub struct LinearMc {
    g: StateSpace,
    w: StateSpace,
    k: Controller,
    k_ss: (Vec<f64>, Vec<f64>, Vec<f64>, f64),
    sc: Scenario,
    sampler: DeltaSampler,
    nominal: bool,
    n_steps: usize,
}

impl LinearMc {
    /// `g`, `w`: continuous SISO models. `k` is used with its own limits replaced by `sc.u_limits` (so its
    /// anti-windup sees the actuator limits).
    pub fn new(
        g: StateSpace,
        w: StateSpace,
        k: &Controller,
        sc: Scenario,
        sampler: DeltaSampler,
        nominal: bool,
    ) -> Result<Self> {
        let n_steps = sc.validate(k.dt())?;
        for (name, m) in [("G", &g), ("W", &w)] {
            m.require_siso(name)?;
            if m.time() != TimeBase::Continuous {
                return invalid(format!("{name} must be continuous"));
            }
        }
        if g.order() == 0 {
            return invalid("G must have at least one state");
        }
        if g.feedthrough() != 0.0 {
            return invalid("G must be strictly proper (D = 0): the loop would be algebraic");
        }
        if g.order() + w.order() + 1 > MAX_PLANT_ORDER {
            return invalid(format!(
                "G and W together exceed {} states",
                MAX_PLANT_ORDER - 1
            ));
        }
        let k_ss = k.to_state_space();
        let kk = with_actuator_limits(k, &sc)?;
        Ok(Self {
            g,
            w,
            k: kk,
            k_ss,
            sc,
            sampler,
            nominal,
            n_steps,
        })
    }

    pub fn scenario(&self) -> &Scenario {
        &self.sc
    }

    /// Delta of run `index` (zero when nominal; the draws are consumed either way).
    fn draw(&self, rng: &mut Rng) -> Delta {
        let d = self.sampler.draw(rng);
        if self.nominal {
            Delta::ZERO
        } else {
            d
        }
    }

    /// Continuous perturbed plant G0 (1 + W Delta): u -> Delta -> W -> (+u) -> G0. Returns (A, B, C).
    pub fn perturbed(&self, delta: &Delta) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (g, w) = (&self.g, &self.w);
        if delta.gain == 0.0 {
            return (g.a_row_major(), g.b_column(), g.c_row());
        }
        let (dx, dd) = delta.ss();
        // A static Delta keeps a decoupled dummy state (pole -1, no output) so that every perturbed plant has
        // the same order and runs can be stepped in lock-step lanes.
        let (ad, bd, cd) = dx.unwrap_or((-1.0, 1.0, 0.0));
        let nd = 1;
        let (nw, ng) = (w.order(), g.order());
        let (wb, wc, wd) = (w.b(), w.c(), w.feedthrough());
        let gb = g.b();
        let n = nd + nw + ng;
        let mut a = vec![0.0; n * n];
        let mut b = vec![0.0; n];
        let mut c = vec![0.0; n];
        let (od, ow, og) = (0, nd, nd + nw);
        // Delta output d1 = cd xd + dd u; W input d1; W output w = Cw xw + Dw d1; G input v = u + w.
        a[0] = ad;
        b[0] = bd;
        for i in 0..nw {
            for j in 0..nw {
                a[(ow + i) * n + ow + j] = w.a()[(i, j)];
            }
            a[(ow + i) * n + od] = wb[i] * cd;
            b[ow + i] = wb[i] * dd;
        }
        for i in 0..ng {
            for j in 0..ng {
                a[(og + i) * n + og + j] = g.a()[(i, j)];
            }
            // v = u + Cw xw + Dw (cd xd + dd u)
            for j in 0..nw {
                a[(og + i) * n + ow + j] = gb[i] * wc[j];
            }
            if nd == 1 {
                a[(og + i) * n + od] = gb[i] * wd * cd;
            }
            b[og + i] = gb[i] * (1.0 + wd * dd);
        }
        c[og..og + ng].copy_from_slice(&g.c_row());
        (a, b, c)
    }

    /// Whether the linear closed loop (plant Phi, Gamma, C; controller cascade) is Schur stable.
    fn closed_loop_stable(&self, phi: &[f64], gam: &[f64], c: &[f64]) -> Result<bool> {
        let np = gam.len();
        let (ka, kb, kc, kd) = &self.k_ss;
        let nk = kb.len();
        let n = np + nk;
        let mut m = vec![0.0; n * n];
        for i in 0..np {
            for j in 0..np {
                m[i * n + j] = phi[i * np + j] - gam[i] * kd * c[j];
            }
            for j in 0..nk {
                m[i * n + np + j] = gam[i] * kc[j];
            }
        }
        for i in 0..nk {
            for j in 0..np {
                m[(np + i) * n + j] = -kb[i] * c[j];
            }
            for j in 0..nk {
                m[(np + i) * n + np + j] = ka[i * nk + j];
            }
        }
        is_schur_stable(&m, n)
    }

    /// Draws run `index`'s Delta and discretises its plant; `Err` holds the metrics of a run that cannot be
    /// stepped (closed loop unstable, or a numerical failure).
    fn prepare(&self, index: usize) -> std::result::Result<Prepared, RunMetrics> {
        let mut rng = Rng::substream(self.sc.seed, index as u64);
        let delta = self.draw(&mut rng);
        let fail = RunMetrics {
            delta,
            ..Default::default()
        };
        let (a, b, c) = self.perturbed(&delta);
        let (phi, gam) = zoh(&a, &b, self.sc.dt).map_err(|_| fail)?;
        if !self.sc.check_poles {
            return Ok(Prepared {
                rng,
                delta,
                phi,
                gam,
                c,
            });
        }
        match self.closed_loop_stable(&phi, &gam, &c) {
            Ok(true) => Ok(Prepared {
                rng,
                delta,
                phi,
                gam,
                c,
            }),
            _ => Err(fail),
        }
    }

    fn simulate_prepared(&self, p: &mut Prepared, trace: Option<&mut Trace>) -> RunMetrics {
        macro_rules! dispatch {
            ($($n:literal)*) => {
                match p.gam.len() {
                    $($n => self.simulate::<$n>(&p.phi, &p.gam, &p.c, &mut p.rng, p.delta, trace),)*
                    _ => RunMetrics { delta: p.delta, ..Default::default() },
                }
            };
        }
        dispatch!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24)
    }

    /// A chunk of runs: lock-step lanes when possible, one by one otherwise.
    fn run_chunk(&self, start: usize, out: &mut [RunMetrics]) {
        let prepared: Vec<_> = (0..out.len()).map(|i| self.prepare(start + i)).collect();
        let order = prepared
            .first()
            .and_then(|p| p.as_ref().ok())
            .map(|p| p.gam.len());
        let uniform = out.len() == LANES
            && prepared
                .iter()
                .all(|p| p.as_ref().ok().map(|p| p.gam.len()) == order);
        if uniform {
            let mut ps: Vec<Prepared> = prepared.into_iter().filter_map(|p| p.ok()).collect();
            macro_rules! lanes {
                ($($n:literal)*) => {
                    match order {
                        $(Some($n) => Some(self.simulate_lanes::<$n>(&mut ps)),)*
                        _ => None,
                    }
                };
            }
            if let Some(res) = lanes!(1 2 3 4 5 6 7 8 9 10 11 12) {
                out.copy_from_slice(&res);
                return;
            }
            for (o, p) in out.iter_mut().zip(ps.iter_mut()) {
                *o = self.simulate_prepared(p, None);
            }
            return;
        }
        for (o, p) in out.iter_mut().zip(prepared) {
            *o = match p {
                Ok(mut p) => self.simulate_prepared(&mut p, None),
                Err(m) => m,
            };
        }
    }

    /// The time loop with the plant order known at compile time (unrolled mat-vec).
    fn simulate<const N: usize>(
        &self,
        phi: &[f64],
        gam: &[f64],
        c: &[f64],
        rng: &mut Rng,
        delta: Delta,
        mut trace: Option<&mut Trace>,
    ) -> RunMetrics {
        let mut pa = [[0.0; N]; N];
        for (i, row) in pa.iter_mut().enumerate() {
            row.copy_from_slice(&phi[i * N..(i + 1) * N]);
        }
        let mut pb = [0.0; N];
        pb.copy_from_slice(gam);
        let mut pc = [0.0; N];
        pc.copy_from_slice(c);
        let mut x = [0.0; N];
        let mut k = self.k.clone();
        let sc = &self.sc;
        let n = self.n_steps;
        let k_dist = sc.k_dist(n);
        let mut acc = Acc::new(sc, k_dist);
        if let Some(t) = trace.as_deref_mut() {
            t.clear(); // keeps the room the caller reserved (`Trace::with_steps`)
        }
        for step in 0..n {
            // Even/odd partial sums halve the dependency chain (the lanes kernel sums the same way).
            let (mut ye, mut yo) = (0.0, 0.0);
            for i in (0..N).step_by(2) {
                ye += pc[i] * x[i];
            }
            for i in (1..N).step_by(2) {
                yo += pc[i] * x[i];
            }
            let mut y = ye + yo;
            if step >= k_dist {
                y += sc.disturbance;
            }
            if y.is_nan() || y.abs() > sc.blowup {
                return RunMetrics {
                    delta,
                    ..Default::default()
                };
            }
            let meas = if sc.noise > 0.0 {
                y + sc.noise * (2.0 * rng.uniform() - 1.0)
            } else {
                y
            };
            let u = clip(k.step(sc.step, meas), sc.u_limits);
            let mut nx = [0.0; N];
            for i in 0..N {
                // Gamma u last: Phi x does not wait for the controller.
                let mut s = 0.0;
                for j in 0..N {
                    s += pa[i][j] * x[j];
                }
                nx[i] = s + pb[i] * u;
            }
            x = nx;
            acc.push(step, y, u);
            if let Some(t) = trace.as_deref_mut() {
                t.r.push(sc.step);
                t.y.push(y);
                t.u.push(u);
            }
        }
        acc.finish(delta)
    }
}

impl Campaign for LinearMc {
    fn n_steps(&self) -> usize {
        self.n_steps
    }

    fn run(&self, index: usize, trace: Option<&mut Trace>) -> RunMetrics {
        match self.prepare(index) {
            Ok(mut p) => self.simulate_prepared(&mut p, trace),
            Err(m) => m,
        }
    }

    fn run_batch(&self, start: usize, out: &mut [RunMetrics]) {
        out.par_chunks_mut(LANES)
            .enumerate()
            .for_each(|(ci, chunk)| self.run_chunk(start + ci * LANES, chunk));
    }
}

/// Randomised airframes around a base one: each listed parameter scaled by (1 + spread U[-1, 1]).
#[derive(Clone, Debug)]
pub struct AirframeSampler {
    pub base: Airframe,
    /// Relative spread (0.2 = +-20 %) of mass, inertia, arm length, rotor poles, max thrust.
    pub spread: f64,
    /// Centre-of-gravity offset, uniform in +-cog (m) per axis.
    pub cog: f64,
}

impl AirframeSampler {
    pub fn draw(&self, rng: &mut Rng) -> Airframe {
        let mut a = self.base.clone();
        let s = self.spread;
        let f = |rng: &mut Rng| 1.0 + s * rng.uniform_range(-1.0, 1.0);
        a.mass *= f(rng);
        for v in a.inertia.iter_mut() {
            *v *= f(rng);
        }
        a.arm_length *= f(rng);
        for v in a.rotor_pole.iter_mut() {
            *v *= f(rng);
        }
        a.max_total_thrust *= f(rng);
        for v in a.cog_offset.iter_mut() {
            *v += self.cog * rng.uniform_range(-1.0, 1.0);
        }
        a
    }
}

/// The nonlinear Monte-Carlo: the controller driving the reference of one axis of the attitude simulator.
#[derive(Clone, Debug)]
pub struct NonlinearMc {
    k: Controller,
    axis: Axis,
    sampler: AirframeSampler,
    sc: Scenario,
    n_steps: usize,
}

impl NonlinearMc {
    pub fn new(k: &Controller, axis: Axis, sampler: AirframeSampler, sc: Scenario) -> Result<Self> {
        let n_steps = sc.validate(k.dt())?;
        if !(sampler.spread.is_finite() && (0.0..1.0).contains(&sampler.spread)) {
            return invalid(format!("spread must be in [0, 1), got {}", sampler.spread));
        }
        if !(sampler.cog.is_finite() && sampler.cog >= 0.0) {
            return invalid(format!("cog must be non-negative, got {}", sampler.cog));
        }
        sampler.base.validate()?;
        // The simulator must accept the controller's sample time.
        let mut probe = FlightSim::new(&sampler.base, 0)?;
        probe.advance(sc.dt, 0.0, 0.0)?;
        let kk = with_actuator_limits(k, &sc)?;
        Ok(Self {
            k: kk,
            axis,
            sampler,
            sc,
            n_steps,
        })
    }
}

impl Campaign for NonlinearMc {
    fn n_steps(&self) -> usize {
        self.n_steps
    }

    fn run(&self, index: usize, mut trace: Option<&mut Trace>) -> RunMetrics {
        let mut rng = Rng::substream(self.sc.seed, index as u64);
        let frame = self.sampler.draw(&mut rng);
        let fail = RunMetrics::default();
        if frame.validate().is_err() {
            return fail;
        }
        let Ok(mut sim) = FlightSim::new(&frame, rng.next_u64()) else {
            return fail;
        };
        let sc = &self.sc;
        let n = self.n_steps;
        let k_dist = sc.k_dist(n);
        let mut acc = Acc::new(sc, k_dist);
        let mut k = self.k.clone();
        if let Some(t) = trace.as_deref_mut() {
            t.clear(); // keeps the room the caller reserved (`Trace::with_steps`)
        }
        let pick = |a: (f64, f64)| if self.axis == Axis::Roll { a.0 } else { a.1 };
        for step in 0..n {
            let d = if step >= k_dist { sc.disturbance } else { 0.0 };
            let y = pick(sim.true_angles()) + d;
            if y.is_nan() || y.abs() > sc.blowup {
                return fail;
            }
            let noise = if sc.noise > 0.0 {
                sc.noise * (2.0 * rng.uniform() - 1.0)
            } else {
                0.0
            };
            let meas = pick(sim.angles()) + d + noise;
            let u = clip(k.step(sc.step, meas), sc.u_limits);
            let (rr, rp) = if self.axis == Axis::Roll {
                (u, 0.0)
            } else {
                (0.0, u)
            };
            if sim.advance(sc.dt, rr, rp).is_err() {
                return fail;
            }
            acc.push(step, y, u);
            if let Some(t) = trace.as_deref_mut() {
                t.r.push(sc.step);
                t.y.push(y);
                t.u.push(u);
            }
        }
        acc.finish(Delta::ZERO)
    }

    fn run_batch(&self, start: usize, out: &mut [RunMetrics]) {
        out.par_iter_mut()
            .enumerate()
            .for_each(|(i, m)| *m = self.run(start + i, None));
    }
}

/// A Monte-Carlo campaign, linear or nonlinear: runs numbered from 0, each a pure function of the scenario's seed
/// and its index (so a run re-run with a trace is the same run).
pub trait Campaign: Sync {
    /// Steps per run (horizon / dt).
    fn n_steps(&self) -> usize;
    /// One run; fills `trace` when given.
    fn run(&self, index: usize, trace: Option<&mut Trace>) -> RunMetrics;
    /// Runs `start .. start + out.len()` in parallel into `out`.
    fn run_batch(&self, start: usize, out: &mut [RunMetrics]);
}

/// Drives `n` runs in batches of `batch`, calling `on_batch(start, results)` after each (progress, Ctrl-C:
/// an `Err` stops the loop and is returned).
pub fn drive(
    n: usize,
    batch: usize,
    mut run_batch: impl FnMut(usize, &mut [RunMetrics]),
    mut on_batch: impl FnMut(usize, &[RunMetrics]) -> Result<()>,
) -> Result<()> {
    if n == 0 {
        return invalid("n must be a positive number of runs");
    }
    let batch = batch.max(1);
    let mut buf = try_filled("the Monte-Carlo batch", batch.min(n), RunMetrics::default())?;
    let mut start = 0;
    while start < n {
        let m = batch.min(n - start);
        run_batch(start, &mut buf[..m]);
        on_batch(start, &buf[..m])?;
        start += m;
    }
    Ok(())
}

/// Error for an interrupted run (Ctrl-C).
pub fn interrupted() -> QuadError {
    QuadError::Interrupted
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::controller::test_support::first_order;

    fn siso(name: &str, a: &[f64], b: &[f64], c: &[f64], d: f64) -> Result<StateSpace> {
        StateSpace::siso(name, a, b, c, d, TimeBase::Continuous)
    }

    /// G = 10 / (s + 10) (first order), W = 0.2, PI controller at 1 kHz.
    fn setup(nominal: bool, sc: Scenario) -> LinearMc {
        setup_w(0.2, nominal, sc)
    }

    /// G = 10 / (s + 10) and the static weight W = `w_gain`.
    fn plant_and_weight(w_gain: f64) -> (StateSpace, StateSpace) {
        (
            siso("G", &[-10.0], &[1.0], &[10.0], 0.0).unwrap(),
            siso("W", &[], &[], &[], w_gain).unwrap(),
        )
    }

    /// The same loop with a static weight W = `w_gain`.
    fn setup_w(w_gain: f64, nominal: bool, sc: Scenario) -> LinearMc {
        let (g, w) = plant_and_weight(w_gain);
        // PI: u = 2 e + 20 int e (forward Euler): x+ = x + dt e, u = 20 x + 2 e.
        let k = first_order(1.0, 1e-3, 20.0, 2.0);
        LinearMc::new(g, w, &k, sc, DeltaSampler::default(), nominal).unwrap()
    }

    #[test]
    fn nominal_noise_free_run_matches_direct_simulation() {
        let sc = Scenario {
            disturbance: 0.0,
            noise: 0.0,
            ..Default::default()
        };
        let mc = setup(true, sc);
        let mut tr = Trace::default();
        let m = mc.run(0, Some(&mut tr));
        assert!(m.stable);
        // Direct loop: ZOH of 10/(s+10) is y+ = p y + (1-p) u.
        let p = (-10.0f64 * 1e-3).exp();
        let (mut y, mut xi) = (0.0, 0.0);
        for k in 0..2000 {
            assert!((tr.y[k] - y).abs() < 1e-12, "k={k}");
            let e = 1.0 - y;
            let u = 20.0 * xi + 2.0 * e;
            xi += 1e-3 * e;
            y = p * y + (1.0 - p) * u;
        }
        assert!(m.settling_time > 0.0 && m.settling_time < 2.0);
    }

    #[test]
    fn deterministic_per_seed_whatever_the_batching() {
        let mc = setup(
            false,
            Scenario {
                seed: 11,
                ..Default::default()
            },
        );
        let mut all = vec![RunMetrics::default(); 40];
        mc.run_batch(0, &mut all);
        let mut parts = vec![RunMetrics::default(); 40];
        let (a, b) = parts.split_at_mut(13);
        mc.run_batch(0, a);
        mc.run_batch(13, b);
        assert_eq!(all, parts);
        // Lock-step lanes and the one-run path give bit-identical results.
        for (i, m) in all.iter().enumerate() {
            assert_eq!(*m, mc.run(i, None));
        }
        assert!(all.iter().all(|m| m.stable));
        assert!(all.iter().any(|m| m.delta.gain != 0.0));
    }

    #[test]
    fn lanes_equal_one_run_path_under_actuator_limits() {
        // Tight limits make the anti-windup act on most steps of the step response.
        let mc = setup(
            false,
            Scenario {
                seed: 5,
                u_limits: Some((-1.5, 1.5)),
                ..Default::default()
            },
        );
        let mut all = vec![RunMetrics::default(); 16];
        mc.run_batch(0, &mut all);
        for (i, m) in all.iter().enumerate() {
            assert_eq!(*m, mc.run(i, None));
        }
        assert!(all.iter().all(|m| m.stable && m.u_peak <= 1.5));
        assert!(all.iter().any(|m| m.u_peak == 1.5));
    }

    #[test]
    fn stability_flag_agrees_with_the_closed_loop_eigenvalues() {
        // |W| = 3: the plant gain 1 + 3 delta changes sign on some draws, so both verdicts occur.
        let mc = setup_w(3.0, false, Scenario::default());
        let mut verdicts = [0usize; 2];
        for i in 0..200 {
            let mut rng = Rng::substream(0, i as u64);
            let delta = mc.draw(&mut rng);
            let (a, b, c) = mc.perturbed(&delta);
            let (phi, gam) = zoh(&a, &b, 1e-3).unwrap();
            // Closed loop by hand: plant (phi, gam, c), PI x+ = x + dt e, u = 20 x + 2 e, e = -y.
            let np = gam.len();
            let n = np + 1;
            let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
            for r in 0..np {
                for col in 0..np {
                    m[(r, col)] = phi[r * np + col] - gam[r] * 2.0 * c[col];
                }
                m[(r, np)] = gam[r] * 20.0;
            }
            for col in 0..np {
                m[(np, col)] = -1e-3 * c[col];
            }
            m[(np, np)] = 1.0;
            let exact = crate::sim::stability::spectral_radius(&m).unwrap() < 1.0;
            assert_eq!(mc.run(i, None).stable, exact, "run {i}, {delta:?}");
            verdicts[exact as usize] += 1;
        }
        assert!(verdicts[0] > 10 && verdicts[1] > 10, "{verdicts:?}");
    }

    #[test]
    fn unstable_loop_is_flagged() {
        // A huge integral gain destabilises the loop: flagged, NaN metrics, no panic.
        let (g, w) = plant_and_weight(0.2);
        let k = first_order(1.0, 1e-3, 1e6, 300.0);
        let mc =
            LinearMc::new(g, w, &k, Scenario::default(), DeltaSampler::default(), true).unwrap();
        let m = mc.run(0, None);
        assert!(!m.stable && m.overshoot.is_nan());
    }

    #[test]
    fn bad_scenarios_rejected() {
        let (g, w) = plant_and_weight(0.2);
        let k = first_order(0.5, 1.0, 1.0, 0.0);
        let mk = |sc: Scenario| {
            LinearMc::new(g.clone(), w.clone(), &k, sc, DeltaSampler::default(), false)
        };
        assert!(mk(Scenario {
            dt: 2e-3,
            ..Default::default()
        })
        .is_err());
        assert!(mk(Scenario {
            noise: f64::NAN,
            ..Default::default()
        })
        .is_err());
        assert!(mk(Scenario {
            horizon: 0.0,
            ..Default::default()
        })
        .is_err());
        assert!(mk(Scenario {
            u_limits: Some((1.0, -1.0)),
            ..Default::default()
        })
        .is_err());
        assert!(drive(0, 10, |_, _| {}, |_, _| Ok(())).is_err());
        assert!(siso("G", &[f64::NAN], &[1.0], &[1.0], 0.0).is_err());
    }
}
