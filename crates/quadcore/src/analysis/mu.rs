//! Structured singular value (mu) of the SISO loop with multiplicative plant uncertainty.
//!
//! The loop: plant `G (1 + W Delta)`, error feedback `u = K (r - y)`, performance outputs `z = [Ws e; Wu u]`.
//! Pulling out `Delta` gives, per frequency, the 3x2 matrix `M` from `[w_Delta; r]` to `[z_Delta; z_s; z_u]`:
//!
//! ```text
//!     M = [ -W T    W T  ]
//!         [ -Ws S   Ws S ]      S = 1/(1 + G K), T = G K S
//!         [ -Wu KS  Wu KS]
//! ```
//!
//! Robust stability (RS) is mu of the 1x1 block `M[0,0]`, i.e. exactly `|W T|`. Robust performance (RP) is mu of
//! `M` for the structure `diag(Delta_unc (1x1), Delta_perf (1x2, full))`. The upper bound minimises
//! `sigma_max(D_L M D_R^-1)` over `D_L = diag(d, 1, 1)`, `D_R = diag(d, 1)`: `log sigma_max` is convex in `ln d`,
//! so a golden-section search on `ln d` finds the global optimum. The lower bound is the Packard-Doyle power
//! iteration; every iterate yields a destabilising `Delta`, so the reported value is a certified lower bound.
//! With two full complex blocks the D-scaled upper bound equals mu, so the two bounds meet.

use crate::error::{check_finite, invalid, QuadError, Result};
use crate::golden::golden_section;
use crate::linalg::{self, ratio_or_zero, C64};
pub use crate::lti::TimeBase;
use crate::lti::{FrequencyEvaluator, StateSpace};
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::convert::Infallible;

/// Whether pole `p` is stable on time base `tb`, with a margin beyond the eigenvalue error of about eps ||A||.
fn is_stable_pole(tb: TimeBase, p: C64, scale: f64) -> bool {
    let tol = 1e-14 * (1.0 + scale);
    match tb {
        TimeBase::Continuous => p.re < -tol,
        TimeBase::Discrete(_) => p.norm() < 1.0 - 1e-10,
    }
}

/// Eigenvalues (`linalg::eigenvalues`), an error naming `name` when they do not converge.
fn eigenvalues(name: &str, a: &DMatrix<f64>) -> Result<Vec<C64>> {
    linalg::eigenvalues(a).map_err(|e| match e {
        QuadError::Numerical(m) => QuadError::Numerical(format!("eigenvalues of {name}: {m}")),
        other => other,
    })
}

fn check_omega(omega: &[f64], tb: TimeBase) -> Result<()> {
    if omega.is_empty() {
        return invalid("omega must hold at least one frequency");
    }
    check_finite("omega", omega)?;
    if let Some(i) = omega.iter().position(|&w| w <= 0.0) {
        return invalid(format!(
            "omega must be positive (rad/s), got {} at index {i}",
            omega[i]
        ));
    }
    if let TimeBase::Discrete(dt) = tb {
        let nyq = std::f64::consts::PI / dt;
        if let Some(i) = omega.iter().position(|&w| w > nyq * (1.0 + 1e-12)) {
            return invalid(format!(
                "omega[{i}] = {} rad/s is above the Nyquist frequency {nyq} rad/s",
                omega[i]
            ));
        }
    }
    Ok(())
}

/// Frequency response of `sys` on the grid `omega` (rad/s).
pub fn freqresp(name: &str, sys: &StateSpace, omega: &[f64], tb: TimeBase) -> Result<Vec<C64>> {
    check_omega(omega, tb)?;
    // balanced: controllers from H-inf synthesis mix entries of 1e-3 and 1e7, and without it the low-frequency
    // response loses about 6 digits
    let ev = FrequencyEvaluator::new(&sys.balanced()?);
    omega
        .par_iter()
        .map(|&w| {
            ev.eval_siso(tb.point(w)).ok_or_else(|| {
                QuadError::InvalidInput(format!(
                    "{name} has a pole on the grid at omega = {w} rad/s"
                ))
            })
        })
        .collect()
}

/// Closed-loop state matrix of `u = K (r - y)`, `y = G u` (states: G's then K's).
pub fn closed_loop_matrix(g: &StateSpace, k: &StateSpace) -> Result<DMatrix<f64>> {
    let (gd, kd) = (g.feedthrough(), k.feedthrough());
    let q = 1.0 + kd * gd;
    if q.abs() < 1e-12 {
        return invalid(
            "the loop is ill-posed: 1 + D_K D_G = 0 (G and K have cancelling feedthrough)",
        );
    }
    let (ng, nk) = (g.order(), k.order());
    let mut a = DMatrix::zeros(ng + nk, ng + nk);
    // u = (C_K x_K - D_K C_G x_G) / q, e = -(C_G x_G + D_G C_K x_K) / q (with r = 0).
    let bg_cg = g.b() * g.c();
    let bg_ck = g.b() * k.c();
    let bk_cg = k.b() * g.c();
    let bk_ck = k.b() * k.c();
    a.view_mut((0, 0), (ng, ng))
        .copy_from(&(g.a() - bg_cg * (kd / q)));
    a.view_mut((0, ng), (ng, nk)).copy_from(&(bg_ck / q));
    a.view_mut((ng, 0), (nk, ng)).copy_from(&(-bk_cg / q));
    a.view_mut((ng, ng), (nk, nk))
        .copy_from(&(k.a() - bk_ck * (gd / q)));
    Ok(a)
}

/// Closed-loop poles of the feedback loop of `G` and `K`.
pub fn closed_loop_poles(g: &StateSpace, k: &StateSpace) -> Result<Vec<C64>> {
    eigenvalues("the closed-loop matrix", &closed_loop_matrix(g, k)?)
}

fn unstable_poles(poles: &[C64], tb: TimeBase, a_norm: f64) -> Vec<C64> {
    poles
        .iter()
        .copied()
        .filter(|&p| !is_stable_pole(tb, p, a_norm))
        .collect()
}

fn fmt_pole(p: C64) -> String {
    if p.im.abs() < 1e-12 * (1.0 + p.re.abs()) {
        format!("{:.6}", p.re)
    } else {
        format!("{:.6}{:+.6}j", p.re, p.im)
    }
}

/// The 3x2 matrix `M` of the module docs at one frequency, rows `[z_Delta, z_s, z_u]`, columns `[w_Delta, r]`.
#[derive(Clone, Copy, Debug)]
pub struct LoopMatrix(pub [[C64; 2]; 3]);

impl LoopMatrix {
    /// From the frequency responses of G, K, W, Ws, Wu at one frequency; `None` if `1 + G K = 0`.
    pub fn from_responses(g: C64, k: C64, w: C64, ws: C64, wu: C64) -> Option<Self> {
        let rd = C64::new(1.0, 0.0) + g * k;
        if rd.norm() == 0.0 || !rd.is_finite() {
            return None;
        }
        let s = rd.inv();
        let col = [w * g * k * s, ws * s, wu * k * s];
        Some(LoopMatrix([
            [-col[0], col[0]],
            [-col[1], col[1]],
            [-col[2], col[2]],
        ]))
    }
}

/// sigma_max of `diag(d,1,1) M diag(1/d,1)`.
fn scaled_sigma_max(m: &LoopMatrix, d: f64) -> f64 {
    let m = &m.0;
    let col0 = [m[0][0], m[1][0] / d, m[2][0] / d];
    let col1 = [m[0][1] * d, m[1][1], m[2][1]];
    let h11: f64 = col0.iter().map(|v| v.norm_sqr()).sum();
    let h22: f64 = col1.iter().map(|v| v.norm_sqr()).sum();
    let h12: C64 = col0.iter().zip(&col1).map(|(a, b)| a.conj() * b).sum();
    let half = 0.5 * (h11 - h22);
    let lam = 0.5 * (h11 + h22) + (half * half + h12.norm_sqr()).sqrt();
    lam.max(0.0).sqrt()
}

/// D-scaled upper bound of RP mu and the optimal scaling `d` (golden section on `ln d`, where `log sigma_max`
/// is convex).
pub fn rp_upper_bound(m: &LoopMatrix) -> (f64, f64) {
    // Centre the search at the ratio of the block gains: the optimum lies within a few decades of it, but a
    // +-35 (natural-log) bracket makes the search global for any data in f64 range.
    let g1: f64 = m.0[0].iter().map(|v| v.norm_sqr()).sum::<f64>().sqrt();
    let g2: f64 = m.0[1..]
        .iter()
        .flat_map(|r| r.iter())
        .map(|v| v.norm_sqr())
        .sum::<f64>()
        .sqrt();
    let centre = if g1 > 0.0 && g2 > 0.0 {
        0.5 * (g2 / g1).ln()
    } else {
        0.0
    };
    let f = |x: f64| Ok::<f64, Infallible>(scaled_sigma_max(m, x.exp()));
    let narrow = |lo: f64, hi: f64| (hi - lo).is_nan() || hi - lo <= 1e-7;
    let Ok((x, v)) = golden_section(f, centre - 35.0, centre + 35.0, 200, narrow, |f1, f2| {
        f1 <= f2
    });
    // The unscaled value is also a valid bound; keep the smaller (guards flat ends of the bracket).
    let v0 = scaled_sigma_max(m, 1.0);
    if v0 < v {
        (v0, 1.0)
    } else {
        (v, x.exp())
    }
}

fn block_norms_out(a: &[C64; 3]) -> [f64; 2] {
    [a[0].norm(), (a[1].norm_sqr() + a[2].norm_sqr()).sqrt()]
}

fn mat_vec(m: &LoopMatrix, b: &[C64; 2]) -> [C64; 3] {
    let m = &m.0;
    [
        m[0][0] * b[0] + m[0][1] * b[1],
        m[1][0] * b[0] + m[1][1] * b[1],
        m[2][0] * b[0] + m[2][1] * b[1],
    ]
}

fn mat_h_vec(m: &LoopMatrix, z: &[C64; 3]) -> [C64; 2] {
    let m = &m.0;
    let mut w = [C64::new(0.0, 0.0); 2];
    for (j, wj) in w.iter_mut().enumerate() {
        *wj = m[0][j].conj() * z[0] + m[1][j].conj() * z[1] + m[2][j].conj() * z[2];
    }
    w
}

/// Certified lower bound from an input vector `b`: with `a = M b` and `Delta_i = b_i a_i^H / |a_i|^2`,
/// `Delta a = b`, so `I - M Delta` is singular and mu >= 1 / sigma_max(Delta) = min_i |a_i| / |b_i|.
fn lower_from(m: &LoopMatrix, b: &[C64; 2]) -> f64 {
    let a = mat_vec(m, b);
    let an = block_norms_out(&a);
    let mut lb = f64::INFINITY;
    for i in 0..2 {
        let bn = b[i].norm();
        if bn > 0.0 {
            if an[i] == 0.0 {
                return 0.0;
            }
            lb = lb.min(an[i] / bn);
        }
    }
    if lb.is_finite() {
        lb
    } else {
        0.0
    }
}

/// Packard-Doyle power iteration for the lower bound of RP mu (full complex blocks).
pub fn rp_lower_bound(m: &LoopMatrix) -> f64 {
    let mut best = 0.0f64;
    // Two starts: the iteration's fixed points depend on the start, and a second costs little.
    for start in [
        [C64::new(1.0, 0.0), C64::new(1.0, 0.0)],
        [C64::new(1.0, 0.0), C64::new(-1.0, 0.0)],
    ] {
        let mut b = start;
        let mut w = start;
        let mut prev = -1.0;
        for _ in 0..200 {
            let a = mat_vec(m, &b);
            let an = block_norms_out(&a);
            let wn = [w[0].norm(), w[1].norm()];
            let z = [
                a[0] * ratio_or_zero(wn[0], an[0]),
                a[1] * ratio_or_zero(wn[1], an[1]),
                a[2] * ratio_or_zero(wn[1], an[1]),
            ];
            w = mat_h_vec(m, &z);
            let wn = [w[0].norm(), w[1].norm()];
            b = [
                w[0] * ratio_or_zero(an[0], wn[0]),
                w[1] * ratio_or_zero(an[1], wn[1]),
            ];
            let nb = (b[0].norm_sqr() + b[1].norm_sqr()).sqrt();
            if nb == 0.0 || !nb.is_finite() {
                break;
            }
            b = [b[0] / nb, b[1] / nb];
            let lb = lower_from(m, &b);
            best = best.max(lb);
            if (lb - prev).abs() <= 1e-14 * lb.abs() {
                break;
            }
            prev = lb;
        }
    }
    best
}

/// Per-frequency results of [`mu_loop`].
#[derive(Clone, Debug, Default)]
pub struct MuCurves {
    /// RS mu = |W T| (exact for one full complex block).
    pub robust_stability: Vec<f64>,
    /// D-scaled upper bound of RP mu.
    pub rp_upper: Vec<f64>,
    /// Power-iteration lower bound of RP mu.
    pub rp_lower: Vec<f64>,
    /// Optimal scaling d of the upper bound (on the uncertainty channel).
    pub d_scale: Vec<f64>,
    /// Nominal performance |[Ws S; Wu K S]| (Euclidean norm of the performance column).
    pub nominal_performance: Vec<f64>,
}

/// One value per model of the SISO uncertain loop of the module docs: nominal plant `g` with the multiplicative
/// cover `(1 + w Delta)`, controller `k` (`u = k (r - y)`), performance weights `ws` on the error and `wu` on the
/// control.
#[derive(Clone, Debug, Default)]
pub struct Loop<T> {
    pub g: T,
    pub k: T,
    pub w: T,
    pub ws: T,
    pub wu: T,
}

/// The loop's models, all on one time base (built by [`UncertainLoop::new`]).
pub type UncertainLoop = Loop<StateSpace>;
/// The loop's frequency responses on one grid.
pub type LoopResponses = Loop<Vec<C64>>;

impl<T> Loop<T> {
    /// The parts with the names errors use.
    fn named(&self) -> [(&'static str, &T); 5] {
        [
            ("G", &self.g),
            ("K", &self.k),
            ("W", &self.w),
            ("Ws", &self.ws),
            ("Wu", &self.wu),
        ]
    }

    /// `f(name, part)` of every part.
    fn try_map<U>(&self, f: impl Fn(&'static str, &T) -> Result<U>) -> Result<Loop<U>> {
        Ok(Loop {
            g: f("G", &self.g)?,
            k: f("K", &self.k)?,
            w: f("W", &self.w)?,
            ws: f("Ws", &self.ws)?,
            wu: f("Wu", &self.wu)?,
        })
    }
}

impl UncertainLoop {
    /// The loop of five SISO models on one time base (errors name the model).
    pub fn new(
        g: StateSpace,
        k: StateSpace,
        w: StateSpace,
        ws: StateSpace,
        wu: StateSpace,
    ) -> Result<Self> {
        let lp = Loop { g, k, w, ws, wu };
        for (name, sys) in lp.named() {
            sys.require_siso(name)?;
            if sys.time() != lp.g.time() {
                return invalid(format!(
                    "{name} is on time base {:?} but G on {:?}: the loop needs one time base",
                    sys.time(),
                    lp.g.time()
                ));
            }
        }
        Ok(lp)
    }

    /// The loop's time base (that of every model).
    pub fn time(&self) -> TimeBase {
        self.g.time()
    }

    /// The five frequency responses on `omega` (rad/s).
    pub fn responses(&self, omega: &[f64]) -> Result<LoopResponses> {
        self.try_map(|name, sys| freqresp(name, sys, omega, self.time()))
    }
}

/// mu curves from the loop's frequency responses on one grid (the closed-loop stability is the caller's business
/// here; [`mu_loop`] checks it).
pub fn mu_from_responses(r: &LoopResponses) -> Result<MuCurves> {
    let n = r.g.len();
    for (name, v) in r.named() {
        if v.len() != n {
            return invalid(format!(
                "{name} has {} frequency points but G has {n}",
                v.len()
            ));
        }
    }
    let (g, k, w, ws, wu) = (&r.g, &r.k, &r.w, &r.ws, &r.wu);
    let rows: Vec<Result<[f64; 5]>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let m =
                LoopMatrix::from_responses(g[i], k[i], w[i], ws[i], wu[i]).ok_or_else(|| {
                    QuadError::InvalidInput(format!(
                        "1 + G K = 0 at frequency index {i}: the loop is singular there"
                    ))
                })?;
            let (ub, d) = rp_upper_bound(&m);
            let lb = rp_lower_bound(&m).min(ub);
            let np = (m.0[1][1].norm_sqr() + m.0[2][1].norm_sqr()).sqrt();
            Ok([m.0[0][1].norm(), ub, lb, d, np])
        })
        .collect();
    let mut out = MuCurves::default();
    for r in rows {
        let r = r?;
        out.robust_stability.push(r[0]);
        out.rp_upper.push(r[1]);
        out.rp_lower.push(r[2]);
        out.d_scale.push(r[3]);
        out.nominal_performance.push(r[4]);
    }
    Ok(out)
}

/// mu of the loop on `omega` (rad/s).
///
/// Fails (naming the argument) when a weight is unstable or the closed loop is not internally stable: mu is only
/// meaningful for a nominally stable loop.
pub fn mu_loop(lp: &UncertainLoop, omega: &[f64]) -> Result<MuCurves> {
    let tb = lp.time();
    check_omega(omega, tb)?;
    for (name, sys) in [("W", &lp.w), ("Ws", &lp.ws), ("Wu", &lp.wu)] {
        let poles = eigenvalues(name, sys.a())?;
        let bad = unstable_poles(&poles, tb, sys.a().norm());
        if let Some(&p) = bad.first() {
            return invalid(format!(
                "{name} must be stable, it has a pole at {}",
                fmt_pole(p)
            ));
        }
    }
    let acl = closed_loop_matrix(&lp.g, &lp.k)?;
    let poles = eigenvalues("the closed-loop matrix", &acl)?;
    let bad = unstable_poles(&poles, tb, acl.norm());
    if !bad.is_empty() {
        let list: Vec<String> = bad.iter().take(4).map(|&p| fmt_pole(p)).collect();
        return invalid(format!(
            "K does not stabilise the loop: {} closed-loop pole(s) not stable, e.g. {}",
            bad.len(),
            list.join(", ")
        ));
    }
    mu_from_responses(&lp.responses(omega)?)
}

/// Loop matrices `M(jw)` (4x4) of the loop with a real gain `(1 + spread delta_r)` and the complex cover
/// `(1 + W Delta)` at the plant input, `g` the nominal plant: from `[w_r, w_c, r, 0]` to `[z_r, z_c, z_s, z_u]`
/// (the zero column pads the 2x1 performance block to 2x2, which leaves mu unchanged). Structure for
/// `analysis::ssv`: RS `[real 1, full 1]` on the leading 2x2, RP `[real 1, full 1, full 2]`.
pub fn mixed_loop_matrices(
    lp: &UncertainLoop,
    omega: &[f64],
    spread: f64,
) -> Result<Vec<DMatrix<C64>>> {
    if !spread.is_finite() || spread < 0.0 {
        return invalid(format!("spread must be finite and >= 0, got {spread}"));
    }
    let Loop {
        g: gr,
        k: kr,
        w: wr,
        ws: wsr,
        wu: wur,
    } = lp.responses(omega)?;
    let one = C64::new(1.0, 0.0);
    let r = C64::new(spread, 0.0);
    (0..omega.len())
        .map(|i| {
            let rd = one + gr[i] * kr[i];
            if rd.norm() == 0.0 {
                return invalid(format!(
                    "1 + G K = 0 at frequency index {i}: the loop is singular there"
                ));
            }
            let s = rd.inv();
            let (t, ks, gs) = (gr[i] * kr[i] * s, kr[i] * s, gr[i] * s);
            let mut m = DMatrix::zeros(4, 4);
            let rows = [
                [-r * t, r * s, r * ks],
                [-wr[i] * t, -wr[i] * t, wr[i] * ks],
                [-wsr[i] * gs, -wsr[i] * gs, wsr[i] * s],
                [-wur[i] * t, -wur[i] * t, wur[i] * ks],
            ];
            for (ri, row) in rows.iter().enumerate() {
                for (ci, v) in row.iter().enumerate() {
                    m[(ri, ci)] = *v;
                }
            }
            Ok(m)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(re: f64, im: f64) -> C64 {
        C64::new(re, im)
    }

    /// 1/(s+1) (s+2)... built as a companion form for tests.
    fn tf(num: &[f64], den: &[f64]) -> StateSpace {
        // Controllable canonical form of a proper TF, den monic after normalisation.
        let n = den.len() - 1;
        let a0 = den[0];
        let den: Vec<f64> = den.iter().map(|v| v / a0).collect();
        let mut nump = vec![0.0; n + 1 - num.len()];
        nump.extend(num.iter().map(|v| v / a0));
        let d = nump[0];
        let mut a = vec![0.0; n * n];
        for j in 0..n {
            a[j] = -den[j + 1];
        }
        for i in 1..n {
            a[i * n + i - 1] = 1.0;
        }
        let mut b = vec![0.0; n];
        if n > 0 {
            b[0] = 1.0;
        }
        let cc: Vec<f64> = (0..n).map(|j| nump[j + 1] - d * den[j + 1]).collect();
        StateSpace::siso("test", &a, &b, &cc, d, TimeBase::Continuous).unwrap()
    }

    fn polyval(p: &[f64], s: C64) -> C64 {
        p.iter().fold(c(0.0, 0.0), |acc, &v| acc * s + v)
    }

    #[test]
    fn freqresp_matches_polynomial_ratio() {
        let num = [1547.4];
        let den = [1.0, 15.493, 444.7756, 2097.6];
        let sys = tf(&num, &den);
        let om: Vec<f64> = (0..50).map(|i| 10f64.powf(-2.0 + 0.1 * i as f64)).collect();
        let h = freqresp("G", &sys, &om, TimeBase::Continuous).unwrap();
        for (w, hv) in om.iter().zip(&h) {
            let s = c(0.0, *w);
            let r = polyval(&num, s) / polyval(&den, s);
            assert!((hv - r).norm() <= 1e-10 * r.norm(), "w={w}: {hv} vs {r}");
        }
    }

    #[test]
    fn freqresp_survives_bad_scaling() {
        // The same model under the similarity diag(1e-4, 1, 1e4): balancing must undo it.
        let sys = tf(&[1547.4], &[1.0, 15.493, 444.7756, 2097.6]);
        let t = [1e-4, 1.0, 1e4];
        let mut a = vec![0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                a[i * 3 + j] = sys.a()[(i, j)] * t[j] / t[i];
            }
        }
        let b: Vec<f64> = (0..3).map(|i| sys.b()[i] / t[i]).collect();
        let c: Vec<f64> = (0..3).map(|i| sys.c()[i] * t[i]).collect();
        let scaled =
            StateSpace::siso("G", &a, &b, &c, sys.feedthrough(), TimeBase::Continuous).unwrap();
        let om: Vec<f64> = (0..60).map(|i| 10f64.powf(-3.0 + 0.1 * i as f64)).collect();
        let h0 = freqresp("G", &sys, &om, TimeBase::Continuous).unwrap();
        let h1 = freqresp("G", &scaled, &om, TimeBase::Continuous).unwrap();
        for (x, y) in h0.iter().zip(&h1) {
            assert!((x - y).norm() <= 1e-12 * x.norm(), "{x} vs {y}");
        }
    }

    #[test]
    fn bounds_meet_the_rank_one_closed_form() {
        // M = x [-1 1] is rank one: mu = |x_1| + |x_p| exactly (Young, Newlin and Doyle).
        let cases = [
            [c(0.3, 0.1), c(0.5, -0.2), c(0.01, 0.02)],
            [c(1e-6, 0.0), c(2.0, 1.0), c(0.3, 0.0)],
            [c(5.0, -3.0), c(1e-5, 1e-5), c(0.0, 0.0)],
            [c(0.0, 0.0), c(0.7, 0.0), c(0.1, 0.0)],
        ];
        for x in cases {
            let m = LoopMatrix([[-x[0], x[0]], [-x[1], x[1]], [-x[2], x[2]]]);
            let exact = x[0].norm() + (x[1].norm_sqr() + x[2].norm_sqr()).sqrt();
            let (ub, _) = rp_upper_bound(&m);
            let lb = rp_lower_bound(&m);
            assert!((ub - exact).abs() <= 1e-9 * exact, "ub {ub} vs {exact}");
            assert!(lb <= ub * (1.0 + 1e-12), "lb {lb} > ub {ub}");
            assert!((lb - exact).abs() <= 1e-6 * exact, "lb {lb} vs {exact}");
        }
    }

    #[test]
    fn bounds_bracket_mu_for_a_general_matrix() {
        // Not rank one: the bounds must still satisfy lb <= ub and, for two full blocks, meet.
        let m = LoopMatrix([
            [c(0.2, 0.1), c(-0.4, 0.3)],
            [c(1.0, -0.5), c(0.3, 0.0)],
            [c(0.0, 0.2), c(0.1, 0.1)],
        ]);
        let (ub, _) = rp_upper_bound(&m);
        let lb = rp_lower_bound(&m);
        assert!(lb <= ub * (1.0 + 1e-12));
        assert!(lb >= 0.95 * ub, "lb {lb} ub {ub}");
        // The upper bound is below the unscaled norm and above the spectral radius of each block.
        assert!(ub <= scaled_sigma_max(&m, 1.0) + 1e-15);
        assert!(ub >= m.0[0][0].norm() - 1e-15);
    }

    #[test]
    fn loop_mu_and_stability() {
        let g = tf(&[1547.4], &[1.0, 15.493, 444.7756, 2097.6]);
        let k = tf(&[0.5, 5.0], &[1.0, 0.0]); // PI
        let w = tf(&[0.5, 1.0], &[0.01, 1.0]);
        let ws = tf(&[0.5], &[1.0, 0.01]);
        let wu = StateSpace::gain(0.05, TimeBase::Continuous).unwrap();
        let om: Vec<f64> = (0..200)
            .map(|i| 10f64.powf(-2.0 + 0.025 * i as f64))
            .collect();
        let lp = |k: &StateSpace, ws: &StateSpace| {
            UncertainLoop::new(g.clone(), k.clone(), w.clone(), ws.clone(), wu.clone()).unwrap()
        };
        let r = mu_loop(&lp(&k, &ws), &om).unwrap();
        for i in 0..om.len() {
            assert!(r.rp_lower[i] <= r.rp_upper[i] * (1.0 + 1e-12));
            assert!(r.rp_lower[i] >= 0.999 * r.rp_upper[i]);
            assert!(
                r.rp_upper[i] >= r.robust_stability[i] && r.rp_upper[i] >= r.nominal_performance[i]
            );
        }
        // A large gain destabilises the loop: reported, not a number.
        let k_bad = tf(&[50.0, 5.0], &[1.0, 0.0]);
        let e = mu_loop(&lp(&k_bad, &ws), &om).unwrap_err();
        assert!(format!("{e}").contains("does not stabilise"), "{e}");
        let ws_bad = tf(&[0.5], &[1.0, -0.01]);
        let e = mu_loop(&lp(&k, &ws_bad), &om).unwrap_err();
        assert!(format!("{e}").contains("Ws must be stable"), "{e}");
        let e = mu_loop(&lp(&k, &ws), &[1.0, 0.0]).unwrap_err();
        assert!(format!("{e}").contains("omega must be positive"), "{e}");
        let kd = StateSpace::gain(0.5, TimeBase::Discrete(1e-3)).unwrap();
        let e = UncertainLoop::new(g.clone(), kd, w.clone(), ws.clone(), wu.clone()).unwrap_err();
        assert!(format!("{e}").contains("one time base"), "{e}");
    }

    #[test]
    fn bad_shapes_are_errors() {
        assert!(
            StateSpace::siso("G", &[1.0, 2.0], &[1.0], &[1.0], 0.0, TimeBase::Continuous).is_err()
        );
        assert!(
            StateSpace::siso("G", &[1.0], &[1.0], &[1.0, 2.0], 0.0, TimeBase::Continuous).is_err()
        );
        assert!(
            StateSpace::siso("G", &[f64::NAN], &[1.0], &[1.0], 0.0, TimeBase::Continuous).is_err()
        );
        let x = vec![c(1.0, 0.0); 3];
        let r = LoopResponses {
            g: x.clone(),
            k: x[..2].to_vec(),
            w: x.clone(),
            ws: x.clone(),
            wu: x,
        };
        assert!(mu_from_responses(&r).is_err());
        assert!(TimeBase::new(Some(-1.0)).is_err());
    }
}
