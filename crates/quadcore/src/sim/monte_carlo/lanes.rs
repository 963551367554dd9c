//! The linear Monte-Carlo's hot loop: `LANES` runs of the same plant order stepped in lock-step.
//!
//! One run's step is a serial chain (output, controller cascade, plant update) that leaves most of the core idle;
//! independent runs side by side fill the SIMD lanes and pipelines. Everything per step is lane-wise: the plant,
//! the controller cascade, the noise generators (xoshiro256++ on lane arrays), the stop test and the metrics.
//! Every lane performs the same IEEE operations in the same order as the one-run path (`LinearMc::simulate` with
//! `Controller::step` and `Acc::push`), so results are bit-identical whichever path a run takes. No fused
//! multiply-add is used for the same reason; on x86-64 the kernel is compiled again for AVX2 and picked at run time,
//! which changes the vector width, never the arithmetic. (An AVX-512 build measured slower on this kernel.)

use super::{Acc, LinearMc, Prepared, RunMetrics};
use crate::runtime::controller::Coeffs;

/// Runs stepped together.
pub(super) const LANES: usize = 8;
const L: usize = LANES;
/// Steps between checks whether every lane has stopped (the check is a horizontal reduction).
const STOP_CHECK_EVERY: usize = 32;

type V = [f64; L];

/// `[f(0), .., f(L-1)]` as a plain indexed loop, which vectorises more reliably than `array::from_fn`.
macro_rules! lanes {
    (|$l:ident| $e:expr) => {{
        let mut r = [Default::default(); L];
        for $l in 0..L {
            r[$l] = $e;
        }
        r
    }};
}

/// `a.max(b)` for the metrics, written as the compare-and-select that maps onto one vector instruction; equal to
/// `f64::max` as the one-run path uses it (a NaN candidate `b` keeps `a`, and `a` is never NaN).
#[inline(always)]
fn keep_max(a: f64, b: f64) -> f64 {
    if b > a {
        b
    } else {
        a
    }
}

/// `v as f64` for v < 2^53 with integer and float bit operations only, so that it vectorises where the ISA has no
/// 64-bit integer conversion (AVX2): both 32-bit halves are placed in the mantissa of a power of two, the power
/// subtracted, and the halves added; every step is exact.
#[inline(always)]
fn exact_to_f64(v: u64) -> f64 {
    const TWO52: u64 = 0x4330_0000_0000_0000; // 2^52
    const TWO84: u64 = 0x4530_0000_0000_0000; // 2^84
    let lo = f64::from_bits(TWO52 | (v & 0xFFFF_FFFF)) - f64::from_bits(TWO52);
    let hi = f64::from_bits(TWO84 | (v >> 32)) - f64::from_bits(TWO84);
    hi + lo
}

/// L xoshiro256++ generators side by side (struct of arrays), each the continuation of its run's `Rng`.
struct LaneRng {
    s: [[u64; L]; 4],
}

impl LaneRng {
    fn gather(p: &[Prepared]) -> Self {
        let st: [[u64; 4]; L] = lanes!(|l| p[l].rng.state());
        Self {
            s: std::array::from_fn(|w| lanes!(|l| st[l][w])),
        }
    }

    fn scatter(&self, p: &mut [Prepared]) {
        for (l, run) in p.iter_mut().enumerate() {
            run.rng.set_state(std::array::from_fn(|w| self.s[w][l]));
        }
    }

    /// One `Rng::uniform` per lane: 53 random bits in [0, 1).
    #[inline(always)]
    fn uniform(&mut self) -> V {
        let [s0, s1, s2, s3] = &mut self.s;
        let out: [u64; L] = lanes!(|l| s0[l]
            .wrapping_add(s3[l])
            .rotate_left(23)
            .wrapping_add(s0[l]));
        let t: [u64; L] = lanes!(|l| s1[l] << 17);
        for l in 0..L {
            s2[l] ^= s0[l];
            s3[l] ^= s1[l];
            s1[l] ^= s2[l];
            s0[l] ^= s3[l];
            s2[l] ^= t[l];
            s3[l] = s3[l].rotate_left(45);
        }
        lanes!(|l| exact_to_f64(out[l] >> 11) * (1.0 / (1u64 << 53) as f64))
    }
}

/// The lanes' state between steps.
struct LaneState<'a, const N: usize> {
    pa: [[V; N]; N],
    pb: [V; N],
    pc: [V; N],
    x: [V; N],
    secs: &'a [Coeffs<f64>],
    kx: Vec<[V; 2]>,
    backup: Vec<[V; 2]>,
    rng: LaneRng,
    // Stop test without per-step branches: the largest |y| so far (NaN-ignoring) and a NaN trap (y * 0 is NaN
    // for a NaN or infinite y and stays NaN); a lane has stopped when either trips.
    y_abs_max: V,
    nan_trap: V,
    // Running metrics (Acc's, lane-wise); `last_out` = last step index outside the band, -1 for none.
    ymax_rel: V,
    last_out: V,
    iae: V,
    u_peak: V,
    d_peak: V,
}

/// Scenario constants of the loop.
struct Consts {
    gain: f64,
    step: f64,
    abs_step: f64,
    dt: f64,
    disturbance: f64,
    noise: f64,
    limits: Option<(f64, f64)>,
}

impl<const N: usize> LaneState<'_, N> {
    /// One sample: output, stop test, noise, controller, plant update, metrics. `POST`: at or after the
    /// disturbance.
    #[inline(always)]
    fn step<const POST: bool>(&mut self, k: usize, c: &Consts) {
        // Output y = C x (+ the disturbance), in the even/odd partial sums of the one-run path.
        let (mut ye, mut yo) = ([0.0; L], [0.0; L]);
        for i in (0..N).step_by(2) {
            ye = lanes!(|l| ye[l] + self.pc[i][l] * self.x[i][l]);
        }
        for i in (1..N).step_by(2) {
            yo = lanes!(|l| yo[l] + self.pc[i][l] * self.x[i][l]);
        }
        let mut y: V = lanes!(|l| ye[l] + yo[l]);
        if POST {
            y = lanes!(|l| y[l] + c.disturbance);
        }
        // NaN or beyond the blow-up level: the run stops counting (its lane keeps stepping, ignored).
        self.y_abs_max = lanes!(|l| keep_max(self.y_abs_max[l], y[l].abs()));
        self.nan_trap = lanes!(|l| self.nan_trap[l] + y[l] * 0.0);
        let meas: V = if c.noise > 0.0 {
            let r = self.rng.uniform();
            lanes!(|l| y[l] + c.noise * (2.0 * r[l] - 1.0))
        } else {
            y
        };
        let e: V = lanes!(|l| c.gain * (c.step - meas[l]));
        if c.limits.is_some() {
            self.backup.copy_from_slice(&self.kx);
        }
        // The cascade: each section's output from its old state, then its delta-form state update.
        let mut s = e;
        for (cf, xs) in self.secs.iter().zip(self.kx.iter_mut()) {
            let [x0, x1] = *xs;
            let out: V = lanes!(|l| cf.h[0] * x0[l] + cf.h[1] * x1[l] + cf.d * s[l]);
            xs[0] = lanes!(|l| x0[l] + (cf.f[0] * x0[l] + cf.f[1] * x1[l] + cf.g[0] * s[l]));
            xs[1] = lanes!(|l| x1[l] + (cf.f[2] * x0[l] + cf.f[3] * x1[l] + cf.g[1] * s[l]));
            s = out;
        }
        let mut u = s;
        if let Some((lo, hi)) = c.limits {
            self.anti_windup(&mut u, &e, lo, hi);
        }
        // Plant update x+ = Phi x + Gamma u (the columns in order, Gamma last, as the one-run path).
        let mut nx = [[0.0; L]; N];
        for (i, nxi) in nx.iter_mut().enumerate() {
            let mut a = [0.0; L];
            for j in 0..N {
                a = lanes!(|l| a[l] + self.pa[i][j][l] * self.x[j][l]);
            }
            *nxi = lanes!(|l| a[l] + self.pb[i][l] * u[l]);
        }
        self.x = nx;
        // Metrics, as Acc::push.
        let rel: V = lanes!(|l| y[l] / c.step);
        let err: V = lanes!(|l| (1.0 - rel[l]).abs());
        if POST {
            self.d_peak = lanes!(|l| keep_max(self.d_peak[l], err[l] * c.abs_step));
        } else {
            self.ymax_rel = lanes!(|l| keep_max(self.ymax_rel[l], rel[l]));
            let kf = k as f64;
            self.last_out = lanes!(|l| if err[l] > 0.02 { kf } else { self.last_out[l] });
        }
        self.iae = lanes!(|l| self.iae[l] + err[l] * c.abs_step * c.dt);
        self.u_peak = lanes!(|l| keep_max(self.u_peak[l], u[l].abs()));
    }

    /// Clamping anti-windup as `Controller::step`, for the lanes whose output left [lo, hi]: clip, and keep the
    /// state update only if the updated state's output for the same error pulls back inside.
    #[inline(always)]
    fn anti_windup(&mut self, u: &mut V, e: &V, lo: f64, hi: f64) {
        for l in 0..L {
            let v = u[l];
            if v <= hi && v >= lo {
                continue;
            }
            u[l] = if v > hi { hi } else { lo };
            let mut s2 = e[l];
            for (cf, xs) in self.secs.iter().zip(self.kx.iter()) {
                s2 = cf.h[0] * xs[0][l] + cf.h[1] * xs[1][l] + cf.d * s2;
            }
            if (v > hi && s2 > v) || (v < lo && s2 < v) {
                for (xs, b) in self.kx.iter_mut().zip(self.backup.iter()) {
                    xs[0][l] = b[0][l];
                    xs[1][l] = b[1][l];
                }
            }
        }
    }

    fn stopped(&self, l: usize, blowup: f64) -> bool {
        self.y_abs_max[l] > blowup || self.y_abs_max[l].is_nan() || self.nan_trap[l].is_nan()
    }

    fn all_stopped(&self, blowup: f64) -> bool {
        (0..L).all(|l| self.stopped(l, blowup))
    }
}

impl LinearMc {
    /// LANES prepared runs of plant order N; `p.len() == LANES`.
    pub(super) fn simulate_lanes<const N: usize>(&self, p: &mut [Prepared]) -> [RunMetrics; L] {
        crate::linalg::vectorised(
            #[inline(always)]
            || self.lanes_kernel::<N>(p),
        )
    }

    #[inline(always)]
    fn lanes_kernel<const N: usize>(&self, p: &mut [Prepared]) -> [RunMetrics; L] {
        assert_eq!(p.len(), L);
        let sc = &self.sc;
        let mut pa = [[[0.0; L]; N]; N];
        let mut pb = [[0.0; L]; N];
        let mut pc = [[0.0; L]; N];
        for (l, run) in p.iter().enumerate() {
            for i in 0..N {
                for (j, row) in pa[i].iter_mut().enumerate() {
                    row[l] = run.phi[i * N + j];
                }
                pb[i][l] = run.gam[i];
                pc[i][l] = run.c[i];
            }
        }
        let secs = self.k.coeffs();
        let limits = sc
            .u_limits
            .filter(|&(lo, hi)| lo > f64::NEG_INFINITY || hi < f64::INFINITY);
        let c = Consts {
            gain: self.k.gain(),
            step: sc.step,
            abs_step: sc.step.abs(),
            dt: sc.dt,
            disturbance: sc.disturbance,
            noise: sc.noise,
            limits,
        };
        let mut st = LaneState::<N> {
            pa,
            pb,
            pc,
            x: [[0.0; L]; N],
            secs,
            kx: vec![[[0.0; L]; 2]; secs.len()],
            backup: vec![[[0.0; L]; 2]; secs.len()],
            rng: LaneRng::gather(p),
            y_abs_max: [0.0; L],
            nan_trap: [0.0; L],
            ymax_rel: [f64::NEG_INFINITY; L],
            last_out: [-1.0; L],
            iae: [0.0; L],
            u_peak: [0.0; L],
            d_peak: [0.0; L],
        };
        let n = self.n_steps;
        let k_dist = sc.k_dist(n);
        for k in 0..n {
            if k % STOP_CHECK_EVERY == 0 && st.all_stopped(sc.blowup) {
                break;
            }
            if k < k_dist {
                st.step::<false>(k, &c);
            } else {
                st.step::<true>(k, &c);
            }
        }
        st.rng.scatter(p);
        std::array::from_fn(|l| {
            if st.stopped(l, sc.blowup) {
                return RunMetrics {
                    delta: p[l].delta,
                    ..Default::default()
                };
            }
            let mut a = Acc::new(sc, k_dist);
            a.ymax_rel = st.ymax_rel[l];
            a.last_out = (st.last_out[l] >= 0.0).then_some(st.last_out[l] as usize);
            a.iae = st.iae[l];
            a.u_peak = st.u_peak[l];
            a.d_peak = st.d_peak[l];
            a.finish(p[l].delta)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::Rng;

    #[test]
    fn exact_conversion_and_uniforms_match_rng() {
        for v in [
            0u64,
            1,
            2,
            (1 << 32) - 1,
            1 << 32,
            (1 << 53) - 1,
            0x0001_2345_6789_abcd,
        ] {
            assert_eq!(exact_to_f64(v), v as f64);
        }
        let mut rngs: Vec<Rng> = (0..L as u64).map(|l| Rng::substream(3, l)).collect();
        let mut lr = LaneRng {
            s: std::array::from_fn(|w| lanes!(|l| rngs[l].state()[w])),
        };
        for _ in 0..1000 {
            let u = lr.uniform();
            for (l, r) in rngs.iter_mut().enumerate() {
                assert_eq!(u[l], r.uniform());
            }
        }
    }
}
