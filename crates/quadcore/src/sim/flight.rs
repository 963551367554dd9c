//! The nonlinear attitude simulator: paper eq. (2) with propeller and body gyroscopic terms, per-motor rotor
//! lag, thrust/drag ~ W^2, motor command limits, the on-board 500 Hz inner loop (zero-order hold between
//! ticks), IMU noise and wind torque, integrated by fixed-step RK4.
//!
//! Time is counted in RK4 steps so that callers stepping at any multiple of the internal step (e.g. an outer
//! controller at 1 kHz) see the inner loop tick exactly every `1 / control_rate` seconds.

use super::airframe::{Airframe, Axis, GRAVITY};
use super::rng::Rng;
use crate::error::{invalid, try_with_capacity, Result};
use crate::lti::StateSpace;
use nalgebra::DVector;

/// State: roll, pitch, yaw (rad), their rates (rad/s), rotor speeds W1..W4 (rad/s).
type State = [f64; 10];

/// Inputs held over one RK4 step.
struct Held {
    u: [f64; 4],
    b: f64,
    wind: [f64; 2],
}

/// One IMU sample: roll, pitch, yaw estimates (rad) and body rates (rad/s).
#[derive(Debug, Clone, Copy, Default)]
struct Imu {
    angle: [f64; 3],
    rate: [f64; 3],
}

/// A steppable simulation of the quadrotor attitude under its inner loop.
#[derive(Debug, Clone)]
pub struct FlightSim {
    p: Airframe,
    seed: u64,
    rng: Rng,
    x: State,
    step: u64,
    h: f64,
    steps_per_tick: u64,
    imu: Imu,
    integral: [f64; 2],
    gust: [f64; 2],
    /// Motor commands applied since the last tick.
    u: [f64; 4],
    /// Axis commands (roll, pitch, yaw) of the last tick, before the mixer.
    v: [f64; 3],
}

#[inline(always)]
fn deriv(p: &Airframe, x: &State, hold: &Held) -> State {
    let [ixx, iyy, izz] = p.inertia;
    let w = [x[6], x[7], x[8], x[9]];
    let thrust = w.map(|wi| hold.b * wi * wi);
    let total: f64 = thrust.iter().sum();
    let l = p.arm_length;
    let [dx, dy] = p.cog_offset;
    // Torques about the centre of gravity: rotor i at (x_i, y_i) = (-l,0), (0,-l), (l,0), (0,l).
    let tau_x = l * (thrust[1] - thrust[3]) + dy * total + hold.wind[0];
    let tau_y = l * (thrust[2] - thrust[0]) - dx * total + hold.wind[1];
    let tau_z = p.drag_factor * (w[0] * w[0] + w[2] * w[2] - w[1] * w[1] - w[3] * w[3]);
    let w_r = w[0] + w[2] - w[1] - w[3];
    let (dphi, dtheta, dpsi) = (x[3], x[4], x[5]);
    let jr = p.rotor_inertia;
    let mut d = [0.0; 10];
    d[0] = dphi;
    d[1] = dtheta;
    d[2] = dpsi;
    d[3] = (jr * dtheta * w_r + (iyy - izz) * dpsi * dtheta + tau_x) / ixx;
    d[4] = (-jr * dphi * w_r + (izz - ixx) * dpsi * dphi + tau_y) / iyy;
    d[5] = (tau_z + (ixx - iyy) * dtheta * dphi) / izz;
    for i in 0..4 {
        // T1/(s+T2) with T1 = T2 omega_max: first-order lag towards omega_max u.
        d[6 + i] = p.rotor_pole[i] * (p.omega_max * hold.u[i] - w[i]);
    }
    d
}

#[inline(always)]
fn axpy(x: &State, k: &State, a: f64) -> State {
    let mut y = *x;
    for i in 0..10 {
        y[i] += a * k[i];
    }
    y
}

impl FlightSim {
    /// A simulator at rest, level, rotors at hover speed. `seed` fixes the sensor noise and wind streams.
    pub fn new(params: &Airframe, seed: u64) -> Result<Self> {
        params.validate()?;
        let mut sim = FlightSim {
            p: params.clone(),
            seed,
            rng: Rng::new(seed),
            x: [0.0; 10],
            step: 0,
            h: 1.0 / params.internal_rate,
            steps_per_tick: params.steps_per_tick() as u64,
            imu: Imu::default(),
            integral: [0.0; 2],
            gust: [0.0; 2],
            u: [0.0; 4],
            v: [0.0; 3],
        };
        sim.reset();
        Ok(sim)
    }

    /// Back to t = 0 at level hover with the original seed: a reset run repeats exactly.
    pub fn reset(&mut self) {
        self.rng = Rng::new(self.seed);
        let hover = self.p.hover_command();
        self.x = [0.0; 10];
        for i in 0..4 {
            self.x[6 + i] = hover * self.p.omega_max;
        }
        self.u = [hover; 4];
        self.v = [0.0; 3];
        self.step = 0;
        self.integral = [0.0; 2];
        // Start the gust in its stationary distribution.
        self.gust = [
            self.rng.normal() * self.p.wind_std,
            self.rng.normal() * self.p.wind_std,
        ];
        self.sample_imu();
    }

    /// The parameters in use.
    pub fn params(&self) -> &Airframe {
        &self.p
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.step as f64 * self.h
    }

    /// The RK4 step (s).
    pub fn internal_step(&self) -> f64 {
        self.h
    }

    /// The inner-loop period (s).
    pub fn control_period(&self) -> f64 {
        self.h * self.steps_per_tick as f64
    }

    /// Measured roll and pitch (rad): the latest 500 Hz attitude estimate, with IMU noise.
    pub fn angles(&self) -> (f64, f64) {
        (self.imu.angle[0], self.imu.angle[1])
    }

    /// True roll and pitch (rad) now.
    pub fn true_angles(&self) -> (f64, f64) {
        (self.x[0], self.x[1])
    }

    /// True yaw (rad) and body rates [roll, pitch, yaw] (rad/s) now.
    pub fn true_yaw_and_rates(&self) -> (f64, [f64; 3]) {
        (self.x[2], [self.x[3], self.x[4], self.x[5]])
    }

    /// Rotor speeds W1..W4 (rad/s).
    pub fn rotor_speeds(&self) -> [f64; 4] {
        [self.x[6], self.x[7], self.x[8], self.x[9]]
    }

    /// Motor commands 1..4 (normalised, within [u_min, u_max]) applied since the last inner-loop tick.
    pub fn motor_commands(&self) -> [f64; 4] {
        self.u
    }

    /// Inner-loop axis commands (roll, pitch, yaw) of the last tick, before mixing and limits.
    pub fn axis_commands(&self) -> [f64; 3] {
        self.v
    }

    /// Thrust factor now (N s^2), after battery sag.
    pub fn thrust_factor_now(&self) -> f64 {
        let sag = (1.0 - self.p.thrust_drift * self.time()).max(0.5);
        self.p.thrust_factor() * sag
    }

    /// Integrates `dt` seconds (a positive multiple of the internal step) holding the references (rad).
    /// The inner loop ticks at its own rate inside, sampling the reference and the IMU.
    pub fn advance(&mut self, dt: f64, ref_roll: f64, ref_pitch: f64) -> Result<()> {
        if !ref_roll.is_finite() || !ref_pitch.is_finite() {
            return invalid(format!(
                "references must be finite, got roll = {ref_roll}, pitch = {ref_pitch}"
            ));
        }
        let steps = self.steps_in(dt)?;
        for _ in 0..steps {
            if self.step.is_multiple_of(self.steps_per_tick) {
                self.tick(ref_roll, ref_pitch);
            }
            self.rk4_step();
            self.step += 1;
            if self.step.is_multiple_of(self.steps_per_tick) {
                // Once per tick is enough to catch a blow-up before it reaches the controller.
                self.check_finite_state()?;
                self.sample_imu();
            }
        }
        Ok(())
    }

    /// Integrates `dt` seconds (a positive multiple of the internal step) under external roll and pitch axis
    /// commands (normalised motor-command differences, as the inner loop's), held over `dt`: the built-in
    /// roll/pitch loop is bypassed (yaw PD, altitude hold, mixer and motor limits stay), then the IMU is
    /// sampled. An external rate controller calling this every `dt` runs at `1 / dt`.
    pub fn advance_commanded(&mut self, dt: f64, cmd_roll: f64, cmd_pitch: f64) -> Result<()> {
        if !cmd_roll.is_finite() || !cmd_pitch.is_finite() {
            return invalid(format!(
                "axis commands must be finite, got roll = {cmd_roll}, pitch = {cmd_pitch}"
            ));
        }
        let steps = self.steps_in(dt)?;
        let v = [cmd_roll, cmd_pitch, self.yaw_command()];
        self.command_motors(v, dt);
        for _ in 0..steps {
            self.rk4_step();
            self.step += 1;
        }
        self.check_finite_state()?;
        self.sample_imu();
        Ok(())
    }

    /// Body rates (roll, pitch) from the latest IMU sample (rad/s, with gyro noise).
    pub fn gyro(&self) -> (f64, f64) {
        (self.imu.rate[0], self.imu.rate[1])
    }

    /// The number of RK4 steps in `dt` (s), which must be a positive whole multiple of the step.
    fn steps_in(&self, dt: f64) -> Result<u64> {
        if !(dt.is_finite() && dt > 0.0) {
            return invalid(format!("dt must be positive and finite, got {dt}"));
        }
        let n = dt / self.h;
        let steps = n.round();
        if steps < 1.0 || (n - steps).abs() > 1e-6 * n.max(1.0) {
            return invalid(format!(
                "dt = {dt} s must be a positive multiple of the internal step {} s",
                self.h
            ));
        }
        Ok(steps as u64)
    }

    fn check_finite_state(&self) -> Result<()> {
        if self.x.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(crate::QuadError::Numerical(format!(
                "simulation diverged at t = {:.4} s",
                self.time()
            )))
        }
    }

    fn sample_imu(&mut self) {
        let (sa, sg) = (self.p.angle_noise, self.p.gyro_noise);
        for i in 0..3 {
            self.imu.angle[i] = self.x[i] + sa * self.rng.normal();
            self.imu.rate[i] = self.x[3 + i] + sg * self.rng.normal();
        }
    }

    /// One inner-loop tick: PD(+I) per axis on the held IMU sample, ideal altitude hold, mixer, limits,
    /// and the next gust sample.
    fn tick(&mut self, ref_roll: f64, ref_pitch: f64) {
        let ts = self.control_period();
        let refs = [ref_roll, ref_pitch];
        let gains = [self.p.roll, self.p.pitch];
        let mut v = [0.0; 3];
        for i in 0..2 {
            let g = gains[i];
            let e = refs[i] - self.imu.angle[i];
            if g.ki > 0.0 {
                let lim = self.p.integral_limit / g.ki;
                self.integral[i] = (self.integral[i] + e * ts).clamp(-lim, lim);
            }
            v[i] = g.kp * (g.kr * refs[i] - self.imu.angle[i]) + g.ki * self.integral[i]
                - g.kd * self.imu.rate[i];
        }
        v[2] = self.yaw_command();
        self.command_motors(v, ts);
    }

    fn yaw_command(&self) -> f64 {
        -self.p.yaw_kp * self.imu.angle[2] - self.p.yaw_kd * self.imu.rate[2]
    }

    /// Axis commands `v` (roll, pitch, yaw) to motor commands held for `ts` seconds: ideal altitude hold, the
    /// mixer, the motor limits, and the next gust sample.
    fn command_motors(&mut self, v: [f64; 3], ts: f64) {
        // Altitude hold: collective for m g / (cos roll cos pitch) with the current thrust factor.
        let tilt = (self.imu.angle[0].cos() * self.imu.angle[1].cos()).max(0.5);
        let b = self.thrust_factor_now();
        let hover = (self.p.mass * GRAVITY / (4.0 * b * tilt)).sqrt() / self.p.omega_max;
        // Mixer: roll torque ~ W2^2 - W4^2, pitch ~ W3^2 - W1^2, yaw ~ W1^2 + W3^2 - W2^2 - W4^2.
        let raw = [
            hover - v[1] + v[2],
            hover + v[0] - v[2],
            hover + v[1] + v[2],
            hover - v[0] - v[2],
        ];
        self.u = raw.map(|ui| ui.clamp(self.p.u_min, self.p.u_max));
        self.v = v;
        if self.p.wind_std > 0.0 {
            let a = (-ts / self.p.wind_tau).exp();
            let q = (1.0 - a * a).sqrt() * self.p.wind_std;
            for g in self.gust.iter_mut() {
                *g = a * *g + q * self.rng.normal();
            }
        }
    }

    fn rk4_step(&mut self) {
        let hold = Held {
            u: self.u,
            b: self.thrust_factor_now(),
            wind: [
                self.p.wind_mean[0] + self.gust[0],
                self.p.wind_mean[1] + self.gust[1],
            ],
        };
        let h = self.h;
        let k1 = deriv(&self.p, &self.x, &hold);
        let k2 = deriv(&self.p, &axpy(&self.x, &k1, 0.5 * h), &hold);
        let k3 = deriv(&self.p, &axpy(&self.x, &k2, 0.5 * h), &hold);
        let k4 = deriv(&self.p, &axpy(&self.x, &k3, h), &hold);
        for i in 0..10 {
            self.x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

/// A whole flight sampled at the inner-loop rate: sample k is taken at t_k, when the loop reads the IMU
/// and computes the commands it then holds until t_{k+1}.
#[derive(Debug, Clone, Default)]
pub struct Flight {
    pub t: Vec<f64>,
    pub ref_roll: Vec<f64>,
    pub ref_pitch: Vec<f64>,
    /// Measured (IMU) angles (rad).
    pub roll: Vec<f64>,
    pub pitch: Vec<f64>,
    pub yaw: Vec<f64>,
    /// True angles (rad).
    pub true_roll: Vec<f64>,
    pub true_pitch: Vec<f64>,
    /// Inner-loop axis commands (normalised motor-command differences).
    pub cmd_roll: Vec<f64>,
    pub cmd_pitch: Vec<f64>,
    /// Motor commands, row-major n x 4.
    pub motors: Vec<f64>,
}

/// Ticks between two calls of a long simulation's `check` (a few milliseconds of work).
pub const CHECK_EVERY: usize = 4096;

/// Simulates `t_end` seconds; `ref_roll`/`ref_pitch` (rad) hold one sample per inner-loop tick
/// (`round(t_end * control_rate)` samples) or are empty for zero.
pub fn simulate(
    params: &Airframe,
    t_end: f64,
    ref_roll: &[f64],
    ref_pitch: &[f64],
    seed: u64,
) -> Result<Flight> {
    simulate_checked(params, t_end, ref_roll, ref_pitch, seed, &mut || Ok(()))
}

/// [`simulate`], calling `check` every [`CHECK_EVERY`] ticks; an error from it (e.g.
/// `QuadError::Interrupted` on Ctrl-C) stops the flight and is returned.
pub fn simulate_checked(
    params: &Airframe,
    t_end: f64,
    ref_roll: &[f64],
    ref_pitch: &[f64],
    seed: u64,
    check: &mut dyn FnMut() -> Result<()>,
) -> Result<Flight> {
    params.validate()?;
    if !(t_end.is_finite() && t_end > 0.0) {
        return invalid(format!("t_end must be positive and finite, got {t_end}"));
    }
    let n = (t_end * params.control_rate).round() as usize;
    if n < 1 {
        return invalid(format!(
            "t_end = {t_end} s is shorter than one inner-loop tick"
        ));
    }
    for (name, r) in [("ref_roll", ref_roll), ("ref_pitch", ref_pitch)] {
        if !r.is_empty() && r.len() != n {
            return invalid(format!(
                "{name} has {} samples; t_end = {t_end} s at {} Hz needs {n} (or none for zero)",
                r.len(),
                params.control_rate
            ));
        }
        crate::error::check_finite(name, r)?;
    }
    let mut sim = FlightSim::new(params, seed)?;
    let ts = sim.control_period();
    // Every record reserved up front (fallibly): a duration beyond memory is an error, not an abort.
    let what = "the flight record";
    let mut f = Flight {
        t: try_with_capacity(what, n)?,
        ref_roll: try_with_capacity(what, n)?,
        ref_pitch: try_with_capacity(what, n)?,
        roll: try_with_capacity(what, n)?,
        pitch: try_with_capacity(what, n)?,
        yaw: try_with_capacity(what, n)?,
        true_roll: try_with_capacity(what, n)?,
        true_pitch: try_with_capacity(what, n)?,
        cmd_roll: try_with_capacity(what, n)?,
        cmd_pitch: try_with_capacity(what, n)?,
        motors: try_with_capacity(what, n.saturating_mul(4))?,
    };
    for k in 0..n {
        if k > 0 && k % CHECK_EVERY == 0 {
            check()?;
        }
        let rr = ref_roll.get(k).copied().unwrap_or(0.0);
        let rp = ref_pitch.get(k).copied().unwrap_or(0.0);
        let (mr, mp) = sim.angles();
        let (tr, tp) = sim.true_angles();
        f.t.push(k as f64 * ts);
        f.ref_roll.push(rr);
        f.ref_pitch.push(rp);
        f.roll.push(mr);
        f.pitch.push(mp);
        f.yaw.push(sim.imu.angle[2]);
        f.true_roll.push(tr);
        f.true_pitch.push(tp);
        sim.advance(ts, rr, rp)?;
        let v = sim.axis_commands();
        f.cmd_roll.push(v[0]);
        f.cmd_pitch.push(v[1]);
        f.motors.extend_from_slice(&sim.motor_commands());
    }
    Ok(f)
}

/// A flight under an external rate controller, one sample per controller period: sample k is what the
/// controller read at t_k (setpoint, gyro) and the command it then held until t_{k+1}.
#[derive(Debug, Clone, Default)]
pub struct RateFlight {
    pub t: Vec<f64>,
    /// Rate setpoint of the flown axis (rad/s).
    pub rate_ref: Vec<f64>,
    /// Gyro rate of the flown axis (rad/s, with noise): the controller's measurement.
    pub rate: Vec<f64>,
    /// True body rate and angle of the flown axis (rad/s, rad).
    pub true_rate: Vec<f64>,
    pub true_angle: Vec<f64>,
    /// The controller's output (axis command before the disturbance, mixer and motor limits).
    pub command: Vec<f64>,
    /// Motor commands after the limits, row-major n x 4.
    pub motors: Vec<f64>,
}

/// Flies an external discrete rate controller `k` (inputs [rate setpoint, gyro rate] in rad/s, one output:
/// the axis command) on both roll and pitch at its sample time, the built-in roll/pitch loop bypassed:
/// `axis` follows `rate_ref` (rad/s, one sample per controller period) with `disturbance` added to its axis
/// command (an input disturbance, or empty for none); the other axis holds a zero rate. Motor limits apply.
/// `check` is called every [`CHECK_EVERY`] periods (an error stops the flight and is returned).
pub fn fly_rate_controller(
    params: &Airframe,
    k: &StateSpace,
    axis: Axis,
    rate_ref: &[f64],
    disturbance: &[f64],
    seed: u64,
    check: &mut dyn FnMut() -> Result<()>,
) -> Result<RateFlight> {
    let dt = match k.dt() {
        Some(dt) => dt,
        None => return invalid("k must be a discrete controller (its sample time is the loop's)"),
    };
    if k.inputs() != 2 || k.outputs() != 1 {
        return invalid(format!(
            "k must have inputs [rate setpoint, rate] and one output, got {} inputs, {} outputs",
            k.inputs(),
            k.outputs()
        ));
    }
    crate::error::check_finite("rate_ref", rate_ref)?;
    crate::error::check_finite("disturbance", disturbance)?;
    let n = rate_ref.len();
    if n < 1 {
        return invalid("rate_ref needs at least one sample");
    }
    if !disturbance.is_empty() && disturbance.len() != n {
        return invalid(format!(
            "disturbance has {} samples; rate_ref has {n} (or give none)",
            disturbance.len()
        ));
    }
    let mut sim = FlightSim::new(params, seed)?;
    sim.steps_in(dt)?;
    let what = "the rate flight record";
    let mut f = RateFlight {
        t: try_with_capacity(what, n)?,
        rate_ref: try_with_capacity(what, n)?,
        rate: try_with_capacity(what, n)?,
        true_rate: try_with_capacity(what, n)?,
        true_angle: try_with_capacity(what, n)?,
        command: try_with_capacity(what, n)?,
        motors: try_with_capacity(what, n.saturating_mul(4))?,
    };
    let on = if axis == Axis::Roll { 0 } else { 1 };
    // one controller state per axis
    let mut x = [DVector::zeros(k.order()), DVector::zeros(k.order())];
    for (step, &r_on) in rate_ref.iter().enumerate() {
        if step > 0 && step % CHECK_EVERY == 0 {
            check()?;
        }
        let (gr, gp) = sim.gyro();
        let gyro = [gr, gp];
        let mut cmd = [0.0; 2];
        for (i, xi) in x.iter_mut().enumerate() {
            let r = if i == on { r_on } else { 0.0 };
            let inp = DVector::from_column_slice(&[r, gyro[i]]);
            cmd[i] = (k.c() * &*xi + k.d() * &inp)[0];
            *xi = k.a() * &*xi + k.b() * &inp;
        }
        let (_, rates) = sim.true_yaw_and_rates();
        let (tr, tp) = sim.true_angles();
        f.t.push(sim.time());
        f.rate_ref.push(r_on);
        f.rate.push(gyro[on]);
        f.true_rate.push(rates[on]);
        f.true_angle.push(if on == 0 { tr } else { tp });
        f.command.push(cmd[on]);
        let mut held = cmd;
        held[on] += disturbance.get(step).copied().unwrap_or(0.0);
        sim.advance_commanded(dt, held[0], held[1])?;
        f.motors.extend_from_slice(&sim.motor_commands());
    }
    Ok(f)
}

/// Small-signal frequency response of the sampled closed inner loop, reference -> true angle of `axis`,
/// by stepped sines of `amplitude` rad without noise or wind: for each `omega` (rad/s) the loop settles, then
/// the first harmonic is taken over whole periods. Returns (re, im) per frequency.
pub fn linear_frf(
    params: &Airframe,
    axis: Axis,
    omega: &[f64],
    amplitude: f64,
) -> Result<Vec<(f64, f64)>> {
    if !(amplitude.is_finite() && amplitude > 0.0) {
        return invalid(format!(
            "amplitude must be positive and finite, got {amplitude}"
        ));
    }
    crate::error::check_finite("omega", omega)?;
    let mut p = params.clone();
    p.angle_noise = 0.0;
    p.gyro_noise = 0.0;
    p.wind_std = 0.0;
    p.wind_mean = [0.0, 0.0];
    p.thrust_drift = 0.0;
    let mut sim = FlightSim::new(&p, 0)?;
    let ts = sim.control_period();
    let mut out = Vec::with_capacity(omega.len());
    for &w in omega {
        if w <= 0.0 || w >= std::f64::consts::PI / ts {
            return invalid(format!(
                "omega = {w} rad/s must be in (0, Nyquist = {})",
                std::f64::consts::PI / ts
            ));
        }
        sim.reset();
        // Settle 3 s (slowest closed-loop pole ~5 rad/s), then fit a sin + b cos + c by least squares over at
        // least two periods and one second (exact at any frequency, no leakage).
        let settle = (3.0 / ts).ceil() as usize;
        let window = ((4.0 * std::f64::consts::PI / w).max(1.0) / ts).ceil() as usize;
        let mut ata = [[0.0; 3]; 3];
        let mut aty = [0.0; 3];
        for k in 0..settle + window {
            let t = k as f64 * ts;
            if k >= settle {
                let (roll, pitch) = sim.true_angles();
                let y = if axis == Axis::Roll { roll } else { pitch };
                let row = [(w * t).sin(), (w * t).cos(), 1.0];
                for i in 0..3 {
                    aty[i] += row[i] * y;
                    for j in 0..3 {
                        ata[i][j] += row[i] * row[j];
                    }
                }
            }
            let r = amplitude * (w * t).sin();
            let (rr, rp) = if axis == Axis::Roll {
                (r, 0.0)
            } else {
                (0.0, r)
            };
            sim.advance(ts, rr, rp)?;
        }
        let c = solve3(ata, aty).ok_or_else(|| {
            crate::QuadError::Numerical(format!("singular sine fit at omega = {w}"))
        })?;
        out.push((c[0] / amplitude, c[1] / amplitude));
    }
    Ok(out)
}

/// Solves the 3x3 system `a x = y` by Cramer's rule (well conditioned here: a sine-fit normal matrix).
fn solve3(a: [[f64; 3]; 3], y: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&a);
    if d.abs() < 1e-300 || !d.is_finite() {
        return None;
    }
    let mut x = [0.0; 3];
    for (col, xi) in x.iter_mut().enumerate() {
        let mut m = a;
        for row in 0..3 {
            m[row][col] = y[row];
        }
        *xi = det(&m) / d;
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet() -> Airframe {
        Airframe {
            angle_noise: 0.0,
            gyro_noise: 0.0,
            ..Airframe::default()
        }
    }

    #[test]
    fn hover_stays_at_rest() {
        let mut sim = FlightSim::new(&quiet(), 1).unwrap();
        sim.advance(5.0, 0.0, 0.0).unwrap();
        let (r, p) = sim.true_angles();
        let (y, rates) = sim.true_yaw_and_rates();
        assert!(
            r.abs() < 1e-12 && p.abs() < 1e-12 && y.abs() < 1e-12,
            "{r} {p} {y}"
        );
        assert!(rates.iter().all(|v| v.abs() < 1e-12));
    }

    #[test]
    fn advance_checks_dt_and_ticks_at_500hz() {
        let mut sim = FlightSim::new(&quiet(), 1).unwrap();
        assert!(sim.advance(0.0003, 0.0, 0.0).is_err());
        assert!(sim.advance(-1.0, 0.0, 0.0).is_err());
        assert!(sim.advance(0.001, f64::NAN, 0.0).is_err());
        // 1 kHz outer steps: the reference given at the 1 ms call between ticks is not sampled.
        sim.advance(0.001, 0.0, 0.1).unwrap();
        sim.advance(0.001, 0.0, 0.0).unwrap();
        assert!((sim.time() - 0.002).abs() < 1e-12);
        assert!(
            sim.axis_commands()[1] > 0.0,
            "tick at t=0 saw the 0.1 rad reference"
        );
    }

    #[test]
    fn step_matches_linear_model_steady_state() {
        let p = quiet();
        let mut sim = FlightSim::new(&p, 0).unwrap();
        sim.advance(3.0, 0.0, 0.02).unwrap();
        let (_, pitch) = sim.true_angles();
        let (gain, c) = p.linear_model(Axis::Pitch);
        assert!((pitch / 0.02 - gain / c[2]).abs() < 0.01, "pitch {pitch}");
    }

    #[test]
    fn motors_stay_within_limits_under_violent_reference() {
        let p = Airframe::default();
        let mut sim = FlightSim::new(&p, 3).unwrap();
        for k in 0..500 {
            let r = if (k / 25) % 2 == 0 { 0.8 } else { -0.8 };
            sim.advance(0.002, r, -r).unwrap();
            for u in sim.motor_commands() {
                assert!((p.u_min..=p.u_max).contains(&u));
            }
            for w in sim.rotor_speeds() {
                assert!(w >= p.u_min * p.omega_max - 1e-9 && w <= p.u_max * p.omega_max + 1e-9);
            }
        }
    }

    #[test]
    fn reset_repeats_and_seed_changes_noise() {
        let p = Airframe::default();
        let mut a = FlightSim::new(&p, 5).unwrap();
        a.advance(0.5, 0.05, 0.0).unwrap();
        let first = a.angles();
        a.reset();
        a.advance(0.5, 0.05, 0.0).unwrap();
        assert_eq!(first, a.angles());
        let mut b = FlightSim::new(&p, 6).unwrap();
        b.advance(0.5, 0.05, 0.0).unwrap();
        assert_ne!(first, b.angles());
    }

    #[test]
    fn gyroscopic_terms_are_the_coupling() {
        // Roll chirp: pitch moves only through the propeller and body gyroscopic terms of eq. (2).
        let n = 2500;
        let r: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 / 500.0;
                0.15 * (2.0 * std::f64::consts::PI * (0.2 * t + 0.4 * t * t)).sin()
            })
            .collect();
        let with = simulate(&quiet(), 5.0, &r, &[], 0).unwrap();
        let peak = |f: &Flight| f.true_pitch.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(peak(&with) > 1e-7, "no coupling at all: {}", peak(&with));
        assert!(peak(&with) < 0.01 * 0.15);
        let no_gyro = Airframe {
            rotor_inertia: 0.0,
            inertia: [2e-3, 2.2e-3, 2e-3],
            ..quiet()
        };
        let without = simulate(&no_gyro, 5.0, &r, &[], 0).unwrap();
        assert_eq!(peak(&without), 0.0);
    }

    /// A discrete PI on the rate error at 400 Hz as a [r, y] -> u state-space controller.
    fn rate_pi(kp: f64, ki: f64, dt: f64) -> StateSpace {
        use nalgebra::DMatrix;
        // x+ = x + dt (r - y); u = ki x + kp (r - y)
        StateSpace::new(
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_row_slice(1, 2, &[dt, -dt]),
            DMatrix::from_element(1, 1, ki),
            DMatrix::from_row_slice(1, 2, &[kp, -kp]),
            crate::lti::TimeBase::Discrete(dt),
        )
        .unwrap()
    }

    #[test]
    fn external_rate_controller_tracks_and_is_checked() {
        let p = quiet();
        let dt = 1.0 / 400.0;
        let k = rate_pi(0.02, 0.2, dt);
        let n = 400;
        let r = vec![0.5; n];
        let f = fly_rate_controller(&p, &k, Axis::Roll, &r, &[], 0, &mut || Ok(())).unwrap();
        assert_eq!(f.t.len(), n);
        assert!((f.t[1] - dt).abs() < 1e-12);
        let last = f.true_rate[n - 1];
        assert!((last - 0.5).abs() < 0.02, "rate {last}");
        assert!((f.true_angle[n - 1] - 0.5 * (n as f64) * dt).abs() < 0.1);
        // an input disturbance: the integral action brings the rate back
        let d = vec![0.01; 4 * n];
        let z = vec![0.0; 4 * n];
        let f = fly_rate_controller(&p, &k, Axis::Pitch, &z, &d, 0, &mut || Ok(())).unwrap();
        let peak = f.true_rate.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(
            peak > 0.0 && f.true_rate[4 * n - 1].abs() < 0.2 * peak,
            "{peak}"
        );
        // the loop rate must be a multiple of the RK4 step, and the controller discrete with [r, y] inputs
        assert!(fly_rate_controller(
            &p,
            &rate_pi(0.02, 0.2, 0.0007),
            Axis::Roll,
            &r,
            &[],
            0,
            &mut || Ok(())
        )
        .is_err());
        assert!(fly_rate_controller(&p, &k, Axis::Roll, &r, &[0.0; 3], 0, &mut || Ok(())).is_err());
        // an interruption stops it
        let long = vec![0.0; 3 * CHECK_EVERY];
        let mut calls = 0;
        let res = fly_rate_controller(&p, &k, Axis::Roll, &long, &[], 0, &mut || {
            calls += 1;
            Err(crate::QuadError::Interrupted)
        });
        assert!(matches!(res, Err(crate::QuadError::Interrupted)) && calls == 1);
    }

    #[test]
    fn simulate_stops_when_checked_says_so() {
        let p = quiet();
        let t_end = 3.0 * CHECK_EVERY as f64 / p.control_rate;
        let mut calls = 0;
        let res = simulate_checked(&p, t_end, &[], &[], 0, &mut || {
            calls += 1;
            if calls == 2 {
                Err(crate::QuadError::Interrupted)
            } else {
                Ok(())
            }
        });
        assert!(matches!(res, Err(crate::QuadError::Interrupted)) && calls == 2);
    }

    #[test]
    fn simulate_checks_lengths() {
        let p = quiet();
        assert!(simulate(&p, 1.0, &[0.0; 10], &[], 0).is_err());
        let f = simulate(&p, 1.0, &[0.01; 500], &[], 0).unwrap();
        assert_eq!(f.t.len(), 500);
        assert_eq!(f.motors.len(), 2000);
        assert!(f.true_roll[499] > 0.005);
    }

    #[test]
    fn frf_close_to_printed_models() {
        let p = Airframe::default();
        let omega = [0.1, 1.0, 5.0, 10.0, 20.0, 30.0, 50.0];
        for axis in [Axis::Pitch, Axis::Roll] {
            let (k, c) = p.linear_model(axis);
            let frf = linear_frf(&p, axis, &omega, 0.01).unwrap();
            for (w, (re, im)) in omega.iter().zip(frf) {
                // k / ((jw)^3 + c2 (jw)^2 + c1 jw + c0)
                let den_re = c[2] - c[0] * w * w;
                let den_im = c[1] * w - w * w * w;
                let mag = k / (den_re * den_re + den_im * den_im).sqrt();
                let m = (re * re + im * im).sqrt();
                assert!((m / mag - 1.0).abs() < 0.1, "{axis:?} w={w}: {m} vs {mag}");
            }
        }
    }
}
