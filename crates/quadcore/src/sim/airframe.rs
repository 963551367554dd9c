//! Parameters of the simulated quadrotor: airframe, rotors, on-board inner attitude loop, sensors, wind.
//!
//! # Where the default numbers come from
//!
//! The paper's vehicle (section 2.3): 570 g all-up mass, 850 g total static thrust, 38 cm from propeller tip to
//! propeller tip, a 500 Hz attitude loop on an STM32F407, MPU-6050 IMU. The model is the paper's eq. (2), a "+"
//! configuration: motors 1 and 3 on the pitch arm (motor 3 at x = +l, motor 1 at x = -l), motors 2 and 4 on the
//! roll arm (motor 2 at y = -l, motor 4 at y = +l), so pitch torque is `b l (W3^2 - W1^2)` and roll torque
//! `b l (W2^2 - W4^2)`.
//!
//! *Geometry and thrust.* With 5 inch propellers (D = 0.127 m) the arm is `l = (0.38 - 0.127) / 2 = 0.1265 m`.
//! A 5 inch propeller makes the 850 g / 4 = 2.08 N per motor at about 1600 rad/s (15 300 rpm, thrust coefficient
//! about 0.1), so `omega_max = 1600 rad/s` and `b = 0.85 g / (4 omega_max^2) = 8.140e-7 N s^2`. Hover needs
//! `W_h = sqrt(m g / 4 b) = 1310 rad/s`, i.e. a command of 0.819 (the paper's thrust-to-weight of 1.49 leaves
//! little headroom, so saturation is real). Drag factor `d = 1.6e-8 N m s^2` (`d / b` = 2 cm, typical), rotor plus
//! bell inertia `J_r = 3e-6 kg m^2`.
//!
//! *Inertia.* Four 45 g motor/ESC/arm lumps at 0.1265 m give 1.44e-3 kg m^2 about each arm axis, plus a
//! 390 g central body (battery along x): `Ixx = 1.9e-3`, `Iyy = 2.2e-3`, `Izz = 3.6e-3 kg m^2`.
//!
//! *Linearised loop.* A rotor follows its command `u in [0, 1]` as `W' = T2 (omega_max u - W)` (the paper's
//! `T1/(s + T2)` with `T1 = T2 omega_max`, so the DC speed is `omega_max u`). The mixer adds `+-v` to the two
//! motors of an axis; since `(W_h + w)^2 - (W_h - w)^2 = 4 W_h w` exactly, the axis sees
//! `theta'' = A v / (s + T2)` with `A = 4 l b W_h T2 omega_max / I`. The inner loop is a 2-DOF PD with the
//! derivative on the gyro rate (no closed-loop zero) and a setpoint weight `kr`:
//! `v = kp (kr r - theta) - kd q`, so
//!
//! `theta / r = A kp kr / (s^3 + T2 s^2 + A kd s + A kp)`.
//!
//! Matching the coefficients of the paper's nominal models (expanded denominators):
//!
//! | axis  | paper model                                   | s^2 = T2  | s^1 = A kd | s^0 = A kp | gain = A kp kr |
//! |-------|-----------------------------------------------|-----------|------------|------------|----------------|
//! | pitch | 1547.4/((s+5.373)(s^2+10.12s+390.4))          | 15.493    | 444.77     | 2097.62    | 1547.4         |
//! | roll  | 2049.8/((s+6.764)(s^2+19.03s+426.2))          | 25.794    | 554.92     | 2882.82    | 2049.8         |
//!
//! The two `T2` differ, so the pitch pair (motors 1, 3) has a 64.5 ms and the roll pair (motors 2, 4) a 38.8 ms
//! rotor time constant (per-motor lags as in eq. 2.4; plausible for differently worn motors/ESC settings, and
//! the only way a shared rotor model gives both printed s^2 coefficients). Then `A_pitch = 13.378 / Iyy = 6081`,
//! `A_roll = 22.272 / Ixx = 11723` (1/s^3 per unit command), hence
//! pitch `kp = 0.34495, kd = 0.073142, kr = 0.73769`; roll `kp = 0.24592, kd = 0.047338, kr = 0.71104`.
//! The setpoint weights reproduce the paper's DC gains below 1 (0.738, 0.711): the flight controller's P term
//! acts on `kr r - theta` (a "b" weight of a 2-DOF PID). The 500 Hz zero-order hold adds about 1 ms of delay;
//! `linear_frf` measures the whole sampled loop and the tests check it stays within 10 % of the printed models.
//!
//! *Yaw* is held at zero by its own PD (`kp = 2, kd = 0.5`, about 12 rad/s). *Sensors*: attitude estimate noise
//! 0.1 deg, gyro noise 0.01 rad/s (1 sigma, vibration included), both sampled at the 500 Hz loop rate.

use crate::error::{invalid, Result};

/// Standard gravity (m/s^2).
pub const GRAVITY: f64 = 9.80665;

/// Gains of one inner attitude loop: `v = kp (kr r - theta) + ki int(r - theta) - kd rate`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisGains {
    /// Proportional gain (motor command per rad).
    pub kp: f64,
    /// Derivative gain on the measured body rate (command per rad/s).
    pub kd: f64,
    /// Integral gain (command per rad s); 0 for the paper's PD loop.
    pub ki: f64,
    /// Setpoint weight of the P term (dimensionless).
    pub kr: f64,
}

/// Everything the simulator needs. Units: SI (kg, m, s, rad, N).
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    /// All-up mass (kg).
    pub mass: f64,
    /// Total static thrust of the four rotors at full command (N).
    pub max_total_thrust: f64,
    /// Rotor centre to centre of gravity (m).
    pub arm_length: f64,
    /// Rotor speed at full command (rad/s): the DC gain T1/T2 of the rotor lag.
    pub omega_max: f64,
    /// Yaw drag factor d: rotor reaction torque = d W^2 (N m s^2).
    pub drag_factor: f64,
    /// Rotor (propeller + bell) inertia J_r (kg m^2).
    pub rotor_inertia: f64,
    /// Body inertia moments [Ixx, Iyy, Izz] (kg m^2).
    pub inertia: [f64; 3],
    /// Rotor lag pole T2 per motor 1..4 (rad/s).
    pub rotor_pole: [f64; 4],
    /// Centre-of-gravity offset [dx, dy] from the geometric centre (m).
    pub cog_offset: [f64; 2],
    /// Battery sag: the thrust factor falls as b (1 - thrust_drift t) (1/s), floored at half.
    pub thrust_drift: f64,
    /// Motor command limits (normalised, full thrust = 1).
    pub u_min: f64,
    pub u_max: f64,
    /// Inner loop gains.
    pub roll: AxisGains,
    pub pitch: AxisGains,
    pub yaw_kp: f64,
    pub yaw_kd: f64,
    /// Anti-windup clamp on each integral term (command units).
    pub integral_limit: f64,
    /// Inner loop (and IMU, and output) rate (Hz).
    pub control_rate: f64,
    /// RK4 integration rate (Hz), an integer multiple of `control_rate`. 2 kHz is already exact to 1e-11 rad
    /// against 16 kHz (every time constant is >= 20 ms), so the default is the 2 kHz floor.
    pub internal_rate: f64,
    /// Attitude-estimate noise, 1 sigma (rad).
    pub angle_noise: f64,
    /// Gyro noise, 1 sigma (rad/s).
    pub gyro_noise: f64,
    /// Mean wind torque [roll, pitch] (N m).
    pub wind_mean: [f64; 2],
    /// Gust torque, 1 sigma per axis (N m), first-order with correlation time `wind_tau` (s).
    pub wind_std: f64,
    pub wind_tau: f64,
}

impl Default for Airframe {
    fn default() -> Self {
        Airframe {
            mass: 0.570,
            max_total_thrust: 0.850 * GRAVITY,
            arm_length: 0.1265,
            omega_max: 1600.0,
            drag_factor: 1.6e-8,
            rotor_inertia: 3.0e-6,
            inertia: [1.9e-3, 2.2e-3, 3.6e-3],
            rotor_pole: [15.493, 25.794, 15.493, 25.794],
            cog_offset: [0.0, 0.0],
            thrust_drift: 0.0,
            u_min: 0.0,
            u_max: 1.0,
            roll: AxisGains {
                kp: 0.24592,
                kd: 0.047338,
                ki: 0.0,
                kr: 0.71104,
            },
            pitch: AxisGains {
                kp: 0.34495,
                kd: 0.073142,
                ki: 0.0,
                kr: 0.73769,
            },
            yaw_kp: 2.0,
            yaw_kd: 0.5,
            integral_limit: 0.15,
            control_rate: 500.0,
            internal_rate: 2000.0,
            angle_noise: 0.1_f64.to_radians(),
            gyro_noise: 0.01,
            wind_mean: [0.0, 0.0],
            wind_std: 0.0,
            wind_tau: 0.5,
        }
    }
}

fn positive(name: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v > 0.0) {
        return invalid(format!("{name} must be positive and finite, got {v}"));
    }
    Ok(())
}

fn non_negative(name: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v >= 0.0) {
        return invalid(format!("{name} must be non-negative and finite, got {v}"));
    }
    Ok(())
}

fn finite(name: &str, v: f64) -> Result<()> {
    if !v.is_finite() {
        return invalid(format!("{name} must be finite, got {v}"));
    }
    Ok(())
}

impl Airframe {
    /// Thrust factor b at full charge (N s^2): thrust of one rotor = b W^2.
    pub fn thrust_factor(&self) -> f64 {
        self.max_total_thrust / (4.0 * self.omega_max * self.omega_max)
    }

    /// Number of RK4 steps per inner-loop tick.
    pub fn steps_per_tick(&self) -> usize {
        (self.internal_rate / self.control_rate).round() as usize
    }

    /// Hover command (normalised) at full charge, level.
    pub fn hover_command(&self) -> f64 {
        (self.mass * GRAVITY / (4.0 * self.thrust_factor())).sqrt() / self.omega_max
    }

    /// Checks every field; the error names the offending one.
    pub fn validate(&self) -> Result<()> {
        positive("mass", self.mass)?;
        positive("max_total_thrust", self.max_total_thrust)?;
        positive("arm_length", self.arm_length)?;
        positive("omega_max", self.omega_max)?;
        non_negative("drag_factor", self.drag_factor)?;
        non_negative("rotor_inertia", self.rotor_inertia)?;
        for (i, v) in self.inertia.iter().enumerate() {
            positive(&format!("inertia[{i}]"), *v)?;
        }
        for (i, v) in self.rotor_pole.iter().enumerate() {
            positive(&format!("rotor_pole[{i}]"), *v)?;
        }
        for (i, v) in self.cog_offset.iter().enumerate() {
            finite(&format!("cog_offset[{i}]"), *v)?;
            if v.abs() >= 0.5 * self.arm_length {
                return invalid(format!(
                    "cog_offset[{i}] = {v} m is not small against arm_length = {} m",
                    self.arm_length
                ));
            }
        }
        non_negative("thrust_drift", self.thrust_drift)?;
        finite("u_min", self.u_min)?;
        finite("u_max", self.u_max)?;
        if !((0.0..1.0).contains(&self.u_min) && self.u_max > self.u_min && self.u_max <= 1.0) {
            return invalid(format!(
                "motor limits must satisfy 0 <= u_min < u_max <= 1, got u_min = {}, u_max = {}",
                self.u_min, self.u_max
            ));
        }
        let hover = self.hover_command();
        if hover >= self.u_max {
            return invalid(format!(
                "max_total_thrust = {} N cannot lift mass = {} kg within u_max = {} (hover command {hover:.3})",
                self.max_total_thrust, self.mass, self.u_max
            ));
        }
        for (name, g) in [("roll", &self.roll), ("pitch", &self.pitch)] {
            non_negative(&format!("{name}.kp"), g.kp)?;
            non_negative(&format!("{name}.kd"), g.kd)?;
            non_negative(&format!("{name}.ki"), g.ki)?;
            non_negative(&format!("{name}.kr"), g.kr)?;
        }
        non_negative("yaw_kp", self.yaw_kp)?;
        non_negative("yaw_kd", self.yaw_kd)?;
        non_negative("integral_limit", self.integral_limit)?;
        positive("control_rate", self.control_rate)?;
        positive("internal_rate", self.internal_rate)?;
        let ratio = self.internal_rate / self.control_rate;
        if ratio < 1.0 || (ratio - ratio.round()).abs() > 1e-9 * ratio {
            return invalid(format!(
                "internal_rate ({} Hz) must be an integer multiple of control_rate ({} Hz)",
                self.internal_rate, self.control_rate
            ));
        }
        if self.internal_rate < 2000.0 {
            return invalid(format!(
                "internal_rate must be at least 2000 Hz for the RK4 step to resolve the rotors, got {}",
                self.internal_rate
            ));
        }
        // RK4 is stable for |lambda h| < 2.78; keep the fastest rotor well inside.
        let fastest = self.rotor_pole.iter().cloned().fold(0.0, f64::max);
        if fastest / self.internal_rate > 0.5 {
            return invalid(format!(
                "rotor_pole up to {fastest} rad/s is too fast for internal_rate = {} Hz",
                self.internal_rate
            ));
        }
        non_negative("angle_noise", self.angle_noise)?;
        non_negative("gyro_noise", self.gyro_noise)?;
        finite("wind_mean[0]", self.wind_mean[0])?;
        finite("wind_mean[1]", self.wind_mean[1])?;
        non_negative("wind_std", self.wind_std)?;
        positive("wind_tau", self.wind_tau)?;
        Ok(())
    }

    /// The continuous-time linearised closed loop of one axis (reference -> angle), ignoring the sampling:
    /// `(gain, [T2, A kd, A kp])` of `gain / (s^3 + c2 s^2 + c1 s + c0)` (PD only, `ki` ignored).
    pub fn linear_model(&self, axis: Axis) -> (f64, [f64; 3]) {
        let (gains, inertia, t2) = match axis {
            Axis::Roll => (
                &self.roll,
                self.inertia[0],
                0.5 * (self.rotor_pole[1] + self.rotor_pole[3]),
            ),
            Axis::Pitch => (
                &self.pitch,
                self.inertia[1],
                0.5 * (self.rotor_pole[0] + self.rotor_pole[2]),
            ),
        };
        let w_h = self.hover_command() * self.omega_max;
        let a = 4.0 * self.arm_length * self.thrust_factor() * w_h * t2 * self.omega_max / inertia;
        (a * gains.kp * gains.kr, [t2, a * gains.kd, a * gains.kp])
    }
}

/// Roll or pitch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    Roll,
    Pitch,
}

impl Axis {
    /// Parses "roll" / "pitch" (case-insensitive).
    pub fn parse(s: &str) -> Result<Axis> {
        match s.trim().to_ascii_lowercase().as_str() {
            "roll" => Ok(Axis::Roll),
            "pitch" => Ok(Axis::Pitch),
            _ => invalid(format!("axis must be 'roll' or 'pitch', got {s:?}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_matches_paper_coefficients() {
        let p = Airframe::default();
        p.validate().unwrap();
        assert!((p.hover_command() - 0.8189).abs() < 1e-3);
        // Paper's expanded denominators (REFERENCE.md): within 0.1 % after rounding the gains.
        let cases = [
            (Axis::Pitch, 1547.4, [15.493, 444.775, 2097.62]),
            (Axis::Roll, 2049.8, [25.794, 554.919, 2882.82]),
        ];
        for (axis, k, c) in cases {
            let (gain, coef) = p.linear_model(axis);
            assert!((gain / k - 1.0).abs() < 1e-3, "{axis:?} gain {gain}");
            for i in 0..3 {
                assert!(
                    (coef[i] / c[i] - 1.0).abs() < 1e-3,
                    "{axis:?} c{i} {}",
                    coef[i]
                );
            }
        }
    }

    #[test]
    fn validation_names_the_field() {
        let error = |p: Airframe| p.validate().unwrap_err().to_string();
        let mut p = Airframe::default();
        p.inertia[1] = -1.0;
        assert!(error(p).contains("inertia[1]"));
        let p = Airframe {
            internal_rate: 1700.0,
            ..Airframe::default()
        };
        assert!(error(p).contains("internal_rate"));
        let p = Airframe {
            mass: 1.0,
            ..Airframe::default()
        };
        assert!(error(p).contains("cannot lift"));
        assert!(Axis::parse("yaw").is_err());
        assert_eq!(Axis::parse(" Pitch").unwrap(), Axis::Pitch);
    }
}
