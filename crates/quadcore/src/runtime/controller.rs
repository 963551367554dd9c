//! The discrete SISO controller u = K (r - y), stepped at its sample time, in f64 or f32.
//!
//! Realisation: a cascade of first/second-order sections in incremental form (see `sections`), built from the
//! poles, zeros and gain of the given state-space model; the gain is applied at the input.
//!
//! Output limits and anti-windup: the output is clipped to [u_min, u_max]; while it is clipped, the state update
//! is skipped whenever it would drive the unclipped output further past the active limit (conditional integration,
//! i.e. state clamping). It needs no tuning, works for any controller order and lets the state move back as soon
//! as the error changes sign.

use crate::error::{invalid, Result};
use crate::linalg::C64;
use crate::lti::{StateSpace, TimeBase};
use crate::runtime::roots::zpk;
use crate::runtime::sections::{sections_from_zpk, Section};
use std::fmt::Debug;
use std::ops::{Add, Mul, Sub};

/// Largest supported number of sections (controller order <= 64).
pub const MAX_SECTIONS: usize = 32;

/// The run-time float type (f32 for a single-precision FPU such as the STM32F4's, or f64).
pub trait Real:
    Copy
    + Default
    + Debug
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Send
    + Sync
{
    /// C type name used by the embedded export.
    const C_TYPE: &'static str;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    /// A C99 literal that converts back to exactly this value.
    fn c_literal(self) -> String;
}

impl Real for f64 {
    const C_TYPE: &'static str = "double";
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    fn c_literal(self) -> String {
        c_lit(format!("{self:e}"), self.is_finite(), self > 0.0, "")
    }
}

impl Real for f32 {
    const C_TYPE: &'static str = "float";
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn c_literal(self) -> String {
        c_lit(format!("{self:e}"), self.is_finite(), self > 0.0, "f")
    }
}

/// Shortest round-trip decimal (Rust's `{:e}`) as a C literal; infinities through `INFINITY` (math.h).
fn c_lit(text: String, finite: bool, positive: bool, suffix: &str) -> String {
    if !finite {
        return if positive {
            "INFINITY".into()
        } else {
            "(-INFINITY)".into()
        };
    }
    format!("{text}{suffix}")
}

/// A section's coefficients in the run-time type.
#[derive(Clone, Copy, Debug, Default)]
pub struct Coeffs<F: Real> {
    pub order: usize,
    pub f: [F; 4],
    pub g: [F; 2],
    pub h: [F; 2],
    pub d: F,
}

impl<F: Real> Coeffs<F> {
    fn from_section(s: &Section) -> Self {
        let c = F::from_f64;
        Self {
            order: s.order,
            f: s.f.map(c),
            g: s.g.map(c),
            h: s.h.map(c),
            d: c(s.d),
        }
    }

    /// Section output from its state and input.
    #[inline(always)]
    fn output(&self, x: &[F; 2], e: F) -> F {
        self.h[0] * x[0] + self.h[1] * x[1] + self.d * e
    }

    /// Next state: x + (F x + g e).
    #[inline(always)]
    fn next(&self, x: &[F; 2], e: F) -> [F; 2] {
        [
            x[0] + (self.f[0] * x[0] + self.f[1] * x[1] + self.g[0] * e),
            x[1] + (self.f[2] * x[0] + self.f[3] * x[1] + self.g[1] * e),
        ]
    }
}

/// The controller, generic over the run-time float type. `Controller` is the f64 one.
#[derive(Clone, Debug)]
pub struct ControllerT<F: Real> {
    gain: F,
    secs: Vec<Coeffs<F>>,
    x: Vec<[F; 2]>,
    u_min: F,
    u_max: F,
    dt: f64,
    design: Vec<Section>,
    gain_f64: f64,
    /// True when a limit is finite (the clipping path is needed).
    limited: bool,
    backup: Vec<[F; 2]>,
}

/// The f64 controller.
pub type Controller = ControllerT<f64>;
/// The f32 controller (single-precision FPU).
pub type Controller32 = ControllerT<f32>;

fn check_common(dt: f64, u_min: f64, u_max: f64) -> Result<()> {
    if !(dt.is_finite() && dt > 0.0) {
        return invalid(format!(
            "dt must be a positive finite sample time in s, got {dt}"
        ));
    }
    if u_min.is_nan() || u_max.is_nan() {
        return invalid("u_min and u_max must not be NaN");
    }
    if u_min > u_max {
        return invalid(format!("u_min ({u_min}) must not exceed u_max ({u_max})"));
    }
    Ok(())
}

impl<F: Real> ControllerT<F> {
    /// From a discrete SISO model x+ = A x + B e, u = C x + D e (its sample time is the controller's).
    pub fn from_model(sys: &StateSpace, u_min: f64, u_max: f64) -> Result<Self> {
        sys.require_siso("K")?;
        let dt = match sys.time() {
            TimeBase::Discrete(dt) => dt,
            TimeBase::Continuous => return invalid("K must be discrete (a sample time dt)"),
        };
        check_common(dt, u_min, u_max)?;
        if sys.order() > 2 * MAX_SECTIONS {
            return invalid(format!(
                "controller order {} exceeds {}",
                sys.order(),
                2 * MAX_SECTIONS
            ));
        }
        let z = zpk(sys)?;
        Self::from_zpk(&z.zeros, &z.poles, z.gain, dt, u_min, u_max)
    }

    /// From zeros, poles (complex ones in conjugate pairs) and gain: K(z) = k prod(z - z_i) / prod(z - p_j).
    pub fn from_zpk(
        zeros: &[C64],
        poles: &[C64],
        gain: f64,
        dt: f64,
        u_min: f64,
        u_max: f64,
    ) -> Result<Self> {
        check_common(dt, u_min, u_max)?;
        if !gain.is_finite() {
            return invalid(format!("gain must be finite, got {gain}"));
        }
        if poles.len() > 2 * MAX_SECTIONS {
            return invalid(format!(
                "controller order {} exceeds {}",
                poles.len(),
                2 * MAX_SECTIONS
            ));
        }
        let design = sections_from_zpk(zeros, poles)?;
        let secs: Vec<Coeffs<F>> = design.iter().map(Coeffs::from_section).collect();
        Ok(Self {
            gain: F::from_f64(gain),
            x: vec![[F::default(); 2]; secs.len()],
            secs,
            u_min: F::from_f64(u_min),
            u_max: F::from_f64(u_max),
            dt,
            limited: u_min > f64::NEG_INFINITY || u_max < f64::INFINITY,
            backup: vec![[F::default(); 2]; design.len()],
            design,
            gain_f64: gain,
        })
    }

    /// From second-order sections in scipy's layout, rows [b0, b1, b2, a0, a1, a2] (a0 != 0); re-paired.
    pub fn from_sos(sos: &[[f64; 6]], dt: f64, u_min: f64, u_max: f64) -> Result<Self> {
        let mut zeros = Vec::new();
        let mut poles = Vec::new();
        let mut gain = 1.0;
        for (i, row) in sos.iter().enumerate() {
            crate::error::check_finite(&format!("sos row {i}"), row)?;
            if row[3] == 0.0 {
                return invalid(format!("sos row {i}: a0 must be non-zero"));
            }
            let (zr, kz) = quad_roots(row[0], row[1], row[2]);
            let (pr, kp) = quad_roots(row[3], row[4], row[5]);
            if zr.len() > pr.len() {
                return invalid(format!("sos row {i} is improper"));
            }
            zeros.extend(zr);
            poles.extend(pr);
            gain *= kz / kp;
        }
        Self::from_zpk(&zeros, &poles, gain, dt, u_min, u_max)
    }

    /// One control step: returns u = K (r - y) clipped to the limits and advances the state.
    #[inline]
    pub fn step(&mut self, r: F, y: F) -> F {
        let e = self.gain * (r - y);
        if !self.limited {
            return self.advance(e);
        }
        self.backup.copy_from_slice(&self.x);
        let v = self.advance(e);
        if v <= self.u_max && v >= self.u_min {
            return v;
        }
        let u = if v > self.u_max {
            self.u_max
        } else {
            self.u_min
        };
        // Conditional integration: the unclipped output the updated state would give for the same error.
        let mut s2 = e;
        for (c, x) in self.secs.iter().zip(self.x.iter()) {
            s2 = c.output(x, s2);
        }
        if (v > self.u_max && s2 > v) || (v < self.u_min && s2 < v) {
            self.x.copy_from_slice(&self.backup);
        }
        u
    }

    /// The cascade in one pass: each section's output from its old state, then its state update in place.
    #[inline(always)]
    fn advance(&mut self, e: F) -> F {
        let mut s = e;
        for (c, x) in self.secs.iter().zip(self.x.iter_mut()) {
            let out = c.output(x, s);
            *x = c.next(x, s);
            s = out;
        }
        s
    }

    /// Steps over whole arrays: `out[k] = step(r[k], y[k])`.
    pub fn run(&mut self, r: &[F], y: &[F], out: &mut [F]) -> Result<()> {
        if r.len() != y.len() || r.len() != out.len() {
            return invalid(format!(
                "reference ({}), measurement ({}) and output ({}) must have the same length",
                r.len(),
                y.len(),
                out.len()
            ));
        }
        for ((o, &ri), &yi) in out.iter_mut().zip(r).zip(y) {
            *o = self.step(ri, yi);
        }
        Ok(())
    }

    /// Zero state.
    pub fn reset(&mut self) {
        self.x.iter_mut().for_each(|x| *x = [F::default(); 2]);
    }

    /// Controller order (number of states).
    pub fn order(&self) -> usize {
        self.secs.iter().map(|c| c.order).sum()
    }

    /// The state (length `order()`), as f64.
    pub fn state(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.order());
        for (c, x) in self.secs.iter().zip(&self.x) {
            v.extend(x[..c.order].iter().map(|xi| xi.to_f64()));
        }
        v
    }

    /// Restores a state returned by `state()`.
    pub fn set_state(&mut self, state: &[f64]) -> Result<()> {
        if state.len() != self.order() {
            return invalid(format!(
                "state must have {} entries, got {}",
                self.order(),
                state.len()
            ));
        }
        crate::error::check_finite("state", state)?;
        let mut k = 0;
        for (c, x) in self.secs.iter().zip(self.x.iter_mut()) {
            *x = [F::default(); 2];
            for xi in x.iter_mut().take(c.order) {
                *xi = F::from_f64(state[k]);
                k += 1;
            }
        }
        Ok(())
    }

    /// Sample time in s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Output limits (u_min, u_max).
    pub fn limits(&self) -> (f64, f64) {
        (self.u_min.to_f64(), self.u_max.to_f64())
    }

    /// Replaces the output limits (NaN or u_min > u_max rejected).
    pub fn set_limits(&mut self, u_min: f64, u_max: f64) -> Result<()> {
        check_common(self.dt, u_min, u_max)?;
        self.u_min = F::from_f64(u_min);
        self.u_max = F::from_f64(u_max);
        self.limited = u_min > f64::NEG_INFINITY || u_max < f64::INFINITY;
        Ok(())
    }

    /// Input gain in the run-time type (as f64).
    pub fn gain(&self) -> f64 {
        self.gain.to_f64()
    }

    /// The input gain as a C literal of the run-time type.
    pub fn gain_literal(&self) -> String {
        self.gain.c_literal()
    }

    /// Section coefficients in the run-time type, cascade order.
    pub fn coeffs(&self) -> &[Coeffs<F>] {
        &self.secs
    }

    /// The same controller (same f64 design) in another float type, state reset.
    /// True while every state is finite: an unstable controller diverges to inf/NaN, which its clipped
    /// output alone would not show once limits are set.
    pub fn state_is_finite(&self) -> bool {
        self.x
            .iter()
            .all(|s| s[0].to_f64().is_finite() && s[1].to_f64().is_finite())
    }

    /// [`Self::cast`], refusing a controller whose gain or section coefficients are not representable in `G`
    /// (beyond its range: f32 turns 1e39 into inf and the controller outputs NaN; or a non-zero gain that
    /// underflows to zero and silences it).
    pub fn try_cast<G: Real>(&self) -> Result<ControllerT<G>> {
        let k = self.cast::<G>();
        let g = k.gain.to_f64();
        if !g.is_finite() || (g == 0.0 && self.gain_f64 != 0.0) {
            return invalid(format!(
                "the controller gain {:e} is not representable in {}",
                self.gain_f64,
                G::C_TYPE
            ));
        }
        for (i, c) in k.secs.iter().enumerate() {
            let all =
                c.f.iter()
                    .chain(&c.g)
                    .chain(&c.h)
                    .chain(std::iter::once(&c.d));
            if all.map(|v| v.to_f64()).any(|v| !v.is_finite()) {
                return invalid(format!(
                    "section {i} of the controller has coefficients beyond the range of {} \
                     (rescale the controller or use precision 'f64')",
                    G::C_TYPE
                ));
            }
        }
        Ok(k)
    }

    pub fn cast<G: Real>(&self) -> ControllerT<G> {
        ControllerT {
            gain: G::from_f64(self.gain_f64),
            secs: self.design.iter().map(Coeffs::from_section).collect(),
            x: vec![[G::default(); 2]; self.design.len()],
            u_min: G::from_f64(self.u_min.to_f64()),
            u_max: G::from_f64(self.u_max.to_f64()),
            dt: self.dt,
            design: self.design.clone(),
            gain_f64: self.gain_f64,
            limited: self.limited,
            backup: vec![[G::default(); 2]; self.design.len()],
        }
    }

    /// Discrete state-space matrices (A row-major, B, C, D) of the cascade as realised in f64.
    pub fn to_state_space(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>, f64) {
        let n = self.order();
        let mut a = vec![0.0; n * n];
        let mut b = vec![0.0; n];
        let mut c = vec![0.0; n];
        // Series: the input of section i is the output of section i-1 (Cprev x_prev + Dprev in_prev).
        // Track the input of the current section as (row vector over states, feed-through) of e.
        let mut in_row = vec![0.0; n];
        let mut in_d = self.gain_f64;
        let mut off = 0;
        for s in &self.design {
            let m = s.order;
            for i in 0..m {
                for j in 0..m {
                    a[(off + i) * n + off + j] = s.f[i * 2 + j] + if i == j { 1.0 } else { 0.0 };
                }
                for (j, r) in in_row.iter().enumerate() {
                    a[(off + i) * n + j] += s.g[i] * r;
                }
                b[off + i] = s.g[i] * in_d;
            }
            let mut out_row: Vec<f64> = in_row.iter().map(|r| s.d * r).collect();
            for i in 0..m {
                out_row[off + i] += s.h[i];
            }
            in_row = out_row;
            in_d *= s.d;
            off += m;
        }
        c.copy_from_slice(&in_row);
        (a, b, c, in_d)
    }
}

/// Roots and leading coefficient of c0 z^2 + c1 z + c2 (degree from the leading non-zero coefficient).
fn quad_roots(c0: f64, c1: f64, c2: f64) -> (Vec<C64>, f64) {
    if c0 != 0.0 {
        let (p, q) = (c1 / c0, c2 / c0);
        let disc = p * p / 4.0 - q;
        let roots = if disc >= 0.0 {
            // Stable form: the larger root first, the other from the product.
            let r1 = -p / 2.0 - p.signum() * disc.sqrt();
            let r1 = if r1 == 0.0 { disc.sqrt() } else { r1 };
            let r2 = if r1 != 0.0 { q / r1 } else { 0.0 };
            vec![C64::new(r1, 0.0), C64::new(r2, 0.0)]
        } else {
            let im = (-disc).sqrt();
            vec![C64::new(-p / 2.0, im), C64::new(-p / 2.0, -im)]
        };
        (roots, c0)
    } else if c1 != 0.0 {
        (vec![C64::new(-c2 / c1, 0.0)], c1)
    } else {
        (vec![], c2)
    }
}

/// Controllers for the crate's tests.
#[cfg(test)]
pub(crate) mod test_support {
    use super::Controller;
    use crate::lti::{StateSpace, TimeBase};

    /// The discrete SISO model (a row-major) at 1 kHz.
    pub fn model(a: &[f64], b: &[f64], c: &[f64], d: f64) -> StateSpace {
        StateSpace::siso("K", a, b, c, d, TimeBase::Discrete(1e-3)).unwrap()
    }

    /// The first-order controller `x+ = a x + b e`, `u = c x + d e` at 1 kHz without output limits.
    pub fn first_order(a: f64, b: f64, c: f64, d: f64) -> Controller {
        let k = model(&[a], &[b], &[c], d);
        Controller::from_model(&k, f64::NEG_INFINITY, f64::INFINITY).unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::{first_order, model};
    use super::*;
    use crate::error::QuadError;

    #[test]
    fn f32_cast_refuses_coefficients_beyond_its_range() {
        // x+ = 0.5 x + e, u = 1e39 x: fine in f64, inf in f32
        let k = first_order(0.5, 1.0, 1e39, 0.0);
        assert!(k.try_cast::<f64>().is_ok());
        assert!(matches!(
            k.try_cast::<f32>(),
            Err(QuadError::InvalidInput(_))
        ));
        let small = Controller::from_model(&model(&[0.5], &[1.0], &[2.0], 0.0), -1.0, 1.0).unwrap();
        assert!(small.try_cast::<f32>().is_ok());
    }

    #[test]
    fn a_diverging_controller_reports_a_non_finite_state() {
        let mut k = first_order(2.0, 1.0, 1.0, 0.0);
        assert!(k.state_is_finite());
        for _ in 0..2000 {
            k.step(1.0, 0.0);
        }
        assert!(!k.state_is_finite());
    }

    fn unlimited(k: &StateSpace) -> Controller {
        Controller::from_model(k, f64::NEG_INFINITY, f64::INFINITY).unwrap()
    }

    /// Plain state-space simulation of (A, B, C, D) for reference.
    fn ss_sim(a: &[f64], b: &[f64], c: &[f64], d: f64, e: &[f64]) -> Vec<f64> {
        let n = b.len();
        let mut x = vec![0.0; n];
        e.iter()
            .map(|&ek| {
                let u = c.iter().zip(&x).map(|(ci, xi)| ci * xi).sum::<f64>() + d * ek;
                let nx: Vec<f64> = (0..n)
                    .map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum::<f64>() + b[i] * ek)
                    .collect();
                x = nx;
                u
            })
            .collect()
    }

    // Tustin PID-like controller: poles 1 (integrator) and 0.9, zeros 0.95 +- 0.03j, gain 2.
    fn pid_like() -> (Vec<f64>, Vec<f64>, Vec<f64>, f64) {
        // Companion form of (2 z^2 - 3.8 z + 1.8068) / (z^2 - 1.9 z + 0.9)
        let (n0, n1, n2) = (2.0, -3.8, 2.0 * (0.95f64.powi(2) + 0.03f64.powi(2)));
        let (a1, a2) = (-1.9, 0.9);
        let a = vec![-a1, -a2, 1.0, 0.0];
        let b = vec![1.0, 0.0];
        let c = vec![n1 - n0 * a1, n2 - n0 * a2];
        (a, b, c, n0)
    }

    #[test]
    fn matches_state_space_simulation() {
        let (a, b, c, d) = pid_like();
        let mut k = unlimited(&model(&a, &b, &c, d));
        assert_eq!(k.order(), 2);
        let e: Vec<f64> = (0..2000).map(|i| (i as f64 * 0.01).sin() + 0.3).collect();
        let want = ss_sim(&a, &b, &c, d, &e);
        let zeros = vec![0.0; e.len()];
        let mut got = vec![0.0; e.len()];
        k.run(&e, &zeros, &mut got).unwrap();
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() <= 1e-11 * scale, "{g} vs {w}");
        }
        // State round trip and reset.
        let s = k.state();
        let u1 = k.step(1.0, 0.0);
        k.set_state(&s).unwrap();
        assert_eq!(k.step(1.0, 0.0), u1);
        k.reset();
        assert!(k.state().iter().all(|v| *v == 0.0));
        assert!(k.set_state(&[1.0]).is_err());
        // The exported state-space is the same system.
        let (a2, b2, c2, d2) = k.to_state_space();
        let again = ss_sim(&a2, &b2, &c2, d2, &e);
        for (g, w) in again.iter().zip(&want) {
            assert!((g - w).abs() <= 1e-11 * scale);
        }
    }

    #[test]
    fn clamps_and_recovers() {
        let (a, b, c, d) = pid_like();
        let mut k = Controller::from_model(&model(&a, &b, &c, d), -1.0, 1.0).unwrap();
        let mut free = unlimited(&model(&a, &b, &c, d));
        for _ in 0..500 {
            assert!(k.step(1.0, 0.0) <= 1.0);
            free.step(1.0, 0.0);
        }
        // The clamped integrator did not wind up: it leaves saturation immediately on a sign change.
        let u = k.step(-1.0, 0.0);
        let uf = free.step(-1.0, 0.0);
        assert!(u < 1.0, "stuck at {u}");
        assert!(uf > 1.0);
    }

    #[test]
    fn f32_close_to_f64_and_bad_input() {
        let (a, b, c, d) = pid_like();
        let k = unlimited(&model(&a, &b, &c, d));
        let mut k64 = k.clone();
        let mut k32: Controller32 = k.cast();
        let mut worst = 0.0f64;
        let mut scale = 0.0f64;
        for i in 0..10_000 {
            let e = (i as f64 * 0.003).sin();
            let u64v = k64.step(e, 0.0);
            let u32v = k32.step(e as f32, 0.0) as f64;
            worst = worst.max((u64v - u32v).abs());
            scale = scale.max(u64v.abs());
        }
        assert!(worst <= 1e-4 * scale, "{worst} vs {scale}");
        let continuous = StateSpace::siso("K", &a, &b, &c, d, TimeBase::Continuous).unwrap();
        assert!(Controller::from_model(&continuous, -1.0, 1.0).is_err());
        assert!(Controller::from_model(&model(&a, &b, &c, d), 1.0, -1.0).is_err());
        assert!(Controller::from_model(&model(&a, &b, &c, d), f64::NAN, 1.0).is_err());
    }

    #[test]
    fn from_sos_and_static_gain() {
        // 3 (1 - 0.5 z^-1) / (1 - 0.9 z^-1): a pole and a zero at the origin besides.
        let mut k =
            Controller::from_sos(&[[3.0, -1.5, 0.0, 1.0, -0.9, 0.0]], 1e-3, -10.0, 10.0).unwrap();
        let u0 = k.step(1.0, 0.0);
        assert!((u0 - 3.0).abs() < 1e-14);
        let u1 = k.step(1.0, 0.0);
        assert!((u1 - (3.0 + 3.0 * 0.4)).abs() < 1e-13);
        let mut g = Controller::from_model(&model(&[], &[], &[], 2.5), -1.0, 1.0).unwrap();
        assert_eq!(g.step(0.2, 0.0), 0.5);
        assert_eq!(g.step(1.0, 0.0), 1.0);
        assert_eq!(g.order(), 0);
    }
}
