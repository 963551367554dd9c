//! Fixed-structure H-inf tuning (the hot loop of `design.hinfstruct`): the worst case over plants of the
//! H-inf norm of the closed loop w -> z of generalized plants P: [w; u] -> [z; y] with a tunable block
//! u = K(theta) y, subject to closed-loop stability of every plant.
//!
//! The norm is evaluated on a logarithmic frequency grid (P's response there is computed once per problem),
//! every local maximum near the top is refined by golden-section search on the exact response, and the
//! gradient comes from the singular vectors at the peak: d sigma = Re(u^H dT v) with
//! dT = P12 (1 - K P22)^-1 dK (I - P22 K)^-1 P21 (Apkarian & Noll 2006). Only the plant of the worst case
//! contributes to the gradient (a subgradient where several tie; BFGS handles the kinks).
//! The controller has one output (one actuator command, any number of measurements), so every inverse above
//! is a scalar division.

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::design::nonsmooth::{bfgs, BfgsOptions, Bounds};
use crate::design::tunable::{BlockValue, TunableSs};
use crate::error::{invalid, QuadError, Result};
use crate::golden::golden_section;
use crate::linalg::{eigenvalues, C64};
use crate::lti::{StateSpace, TimeBase};
use crate::sim::rng::Rng;

/// A generalized plant x' = A x + B [w; u], [z; y] = C x + D [w; u] (or discrete with sample time `dt`): the one
/// state-space model (`lti::StateSpace`, with its time base) and the partition of its inputs and outputs.
#[derive(Debug, Clone)]
pub struct GenPlant {
    pub sys: StateSpace,
    pub nw: usize,
    pub nu: usize,
    pub nz: usize,
    pub ny: usize,
}

impl GenPlant {
    /// `nw` exogenous inputs (the rest of B's columns are controls), `ny` measurements (the last rows of C).
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
        nw: usize,
        ny: usize,
        dt: Option<f64>,
    ) -> Result<Self> {
        let sys = TimeBase::new(dt)
            .and_then(|time| StateSpace::new(a, b, c, d, time))
            .map_err(|e| match e {
                QuadError::InvalidInput(m) => QuadError::InvalidInput(format!("plant: {m}")),
                other => other,
            })?;
        let (ni, no) = (sys.inputs(), sys.outputs());
        if nw == 0 || nw >= ni {
            return invalid(format!(
                "plant: nw = {nw} exogenous inputs leaves no control input among {ni} inputs"
            ));
        }
        if ny == 0 || ny >= no {
            return invalid(format!(
                "plant: ny = {ny} measurements leaves no error output among {no} outputs"
            ));
        }
        Ok(Self {
            sys,
            nw,
            nu: ni - nw,
            nz: no - ny,
            ny,
        })
    }

    /// The sample time (s), `None` for a continuous plant.
    pub fn dt(&self) -> Option<f64> {
        self.sys.dt()
    }

    fn point(&self, omega: f64) -> C64 {
        self.sys.time().point(omega)
    }

    /// P at frequency `omega` (rad/s), row-major (nz + ny) x (nw + nu).
    pub fn response(&self, omega: f64) -> Result<Vec<C64>> {
        let g = self.sys.eval(self.point(omega)).map_err(|_| {
            QuadError::Numerical(format!("plant has a pole at omega = {omega} rad/s"))
        })?;
        let (p, m) = (g.nrows(), g.ncols());
        Ok((0..p * m).map(|k| g[(k / m, k % m)]).collect())
    }

    /// The default grid: `per_decade` points per decade from 1/100 of the slowest pole to 100 times the
    /// fastest (continuous) or to the Nyquist frequency (discrete).
    pub fn default_grid(&self, per_decade: usize) -> Result<Vec<f64>> {
        let ev = self.sys.poles()?;
        let mags: Vec<f64> = ev
            .iter()
            .map(|l| match self.dt() {
                None => l.norm(),
                Some(t) => {
                    if l.norm() > 0.0 {
                        l.ln().norm() / t
                    } else {
                        0.0
                    }
                }
            })
            .filter(|m| *m > 1e-12)
            .collect();
        let (mut lo, mut hi) = if mags.is_empty() {
            (1e-2, 1e3)
        } else {
            let mn = mags.iter().cloned().fold(f64::INFINITY, f64::min);
            let mx = mags.iter().cloned().fold(0.0, f64::max);
            (mn / 100.0, mx * 100.0)
        };
        if let Some(t) = self.dt() {
            hi = std::f64::consts::PI / t;
            lo = lo.min(hi * 1e-4);
        }
        lo = lo.max(hi * 1e-14);
        let decades = (hi / lo).log10();
        let k = ((decades * per_decade as f64).ceil() as usize).max(8);
        Ok((0..=k)
            .map(|i| lo * 10f64.powf(decades * i as f64 / k as f64))
            .collect())
    }
}

/// A plant with its response precomputed on a frequency grid.
#[derive(Debug, Clone)]
pub struct PlantGrid {
    pub plant: GenPlant,
    pub omega: Vec<f64>,
    resp: Vec<Vec<C64>>,
}

impl PlantGrid {
    pub fn new(plant: GenPlant, omega: Vec<f64>) -> Result<Self> {
        if omega.len() < 3 {
            return invalid("frequency grid: needs at least 3 frequencies");
        }
        if omega
            .windows(2)
            .any(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
            || omega[0].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        {
            return invalid("frequency grid: must be positive and strictly increasing");
        }
        if let Some(t) = plant.dt() {
            if omega[omega.len() - 1] > std::f64::consts::PI / t * (1.0 + 1e-12) {
                return invalid(
                    "frequency grid: exceeds the Nyquist frequency of the discrete plant",
                );
            }
        }
        let resp = omega
            .iter()
            .map(|&w| plant.response(w))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { plant, omega, resp })
    }
}

/// Per-plant outcome of an evaluation.
#[derive(Debug, Clone)]
pub struct PlantEval {
    /// Peak of the largest singular value (inf when the loop is unstable).
    pub norm: f64,
    /// Peak frequency, rad/s.
    pub omega: f64,
    pub stable: bool,
    /// Largest real part (continuous) or modulus (discrete) of the closed-loop poles.
    pub abscissa: f64,
    /// d norm / d theta at the peak (empty unless asked, or when unstable).
    pub grad: Vec<f64>,
    /// Each loop constraint's peak divided by its bound (<= 1: satisfied).
    pub constraints: Vec<f64>,
    /// Their gradients (empty unless asked).
    pub constraint_grads: Vec<Vec<f64>>,
}

/// Solves M^T y = rhs in place for the small complex square M (row-major, destroyed); false if singular.
fn solve_transposed(n: usize, m: &mut [C64], rhs: &mut [C64]) -> bool {
    // transpose into column elimination: work on mt[i][j] = m[j][i]
    for i in 0..n {
        for j in (i + 1)..n {
            m.swap(i * n + j, j * n + i);
        }
    }
    solve_in_place(n, m, rhs)
}

/// Gaussian elimination with partial pivoting, row-major M, one right-hand side.
fn solve_in_place(n: usize, m: &mut [C64], rhs: &mut [C64]) -> bool {
    for col in 0..n {
        let mut piv = col;
        let mut best = m[col * n + col].norm();
        for r in (col + 1)..n {
            let v = m[r * n + col].norm();
            if v > best {
                best = v;
                piv = r;
            }
        }
        if best == 0.0 || !best.is_finite() {
            return false;
        }
        if piv != col {
            for k in 0..n {
                m.swap(col * n + k, piv * n + k);
            }
            rhs.swap(col, piv);
        }
        let inv = C64::new(1.0, 0.0) / m[col * n + col];
        for r in (col + 1)..n {
            let f = m[r * n + col] * inv;
            if f != C64::new(0.0, 0.0) {
                for k in col..n {
                    let v = m[col * n + k];
                    m[r * n + k] -= f * v;
                }
                let v = rhs[col];
                rhs[r] -= f * v;
            }
        }
    }
    for col in (0..n).rev() {
        let mut acc = rhs[col];
        for k in (col + 1)..n {
            acc -= m[col * n + k] * rhs[k];
        }
        rhs[col] = acc / m[col * n + col];
    }
    true
}

/// The block's frequency response pieces at one point: K (1 x ny) and, for gradients, Y = Ck (sI - Ak)^-1.
struct BlockFreq {
    k: Vec<C64>,
    y: Vec<C64>,
}

/// Scratch buffers of one sweep.
struct Scratch {
    m: Vec<C64>,
    y: Vec<C64>,
}

fn block_at(bv: &BlockValue, s: C64, scratch: &mut Scratch) -> Option<BlockFreq> {
    let nk = bv.sys.a().nrows();
    let ny = bv.sys.b().ncols();
    scratch.m.clear();
    for i in 0..nk {
        for j in 0..nk {
            let d = if i == j { s } else { C64::new(0.0, 0.0) };
            scratch.m.push(d - bv.sys.a()[(i, j)]);
        }
    }
    scratch.y.clear();
    scratch
        .y
        .extend((0..nk).map(|j| C64::new(bv.sys.c()[(0, j)], 0.0)));
    if nk > 0 && !solve_transposed(nk, &mut scratch.m, &mut scratch.y) {
        return None;
    }
    let k = (0..ny)
        .map(|j| {
            let mut acc = C64::new(bv.sys.d()[(0, j)], 0.0);
            for (i, yi) in scratch.y.iter().enumerate() {
                acc += yi * bv.sys.b()[(i, j)];
            }
            acc
        })
        .collect();
    Some(BlockFreq {
        k,
        y: scratch.y.clone(),
    })
}

/// The closed loop T (nz x nw, row-major) from P's response and K, and the scalar rho = 1 / (1 - K P22).
fn closed(p: &[C64], pl: &GenPlant, k: &[C64]) -> Option<(Vec<C64>, C64, Vec<C64>)> {
    let (nw, nz, ny) = (pl.nw, pl.nz, pl.ny);
    let m = nw + 1;
    let mut kp22 = C64::new(0.0, 0.0);
    for j in 0..ny {
        kp22 += k[j] * p[(nz + j) * m + nw];
    }
    let den = C64::new(1.0, 0.0) - kp22;
    if den.norm() < 1e-300 {
        return None;
    }
    let rho = C64::new(1.0, 0.0) / den;
    // K P21 (1 x nw)
    let kp21: Vec<C64> = (0..nw)
        .map(|c| (0..ny).map(|j| k[j] * p[(nz + j) * m + c]).sum())
        .collect();
    let mut t = Vec::with_capacity(nz * nw);
    for i in 0..nz {
        let p12 = p[i * m + nw] * rho;
        for c in 0..nw {
            t.push(p[i * m + c] + p12 * kp21[c]);
        }
    }
    Some((t, rho, kp21))
}

/// Largest singular value of the nz x nw matrix T and its singular vectors (u, v) when asked.
fn sigma(t: &[C64], nz: usize, nw: usize, vectors: bool) -> (f64, Vec<C64>, Vec<C64>) {
    if nw == 1 || nz == 1 {
        let s = t.iter().map(|v| v.norm_sqr()).sum::<f64>().sqrt();
        if !vectors {
            return (s, Vec::new(), Vec::new());
        }
        let inv = if s > 0.0 { 1.0 / s } else { 0.0 };
        return if nw == 1 {
            (
                s,
                t.iter().map(|v| v * inv).collect(),
                vec![C64::new(1.0, 0.0)],
            )
        } else {
            (
                s,
                vec![C64::new(1.0, 0.0)],
                t.iter().map(|v| v.conj() * inv).collect(),
            )
        };
    }
    let m = DMatrix::from_fn(nz, nw, |i, j| t[i * nw + j]);
    let svd = m.svd(vectors, vectors);
    let (imax, smax) =
        svd.singular_values.iter().enumerate().fold(
            (0, 0.0),
            |acc, (i, &v)| if v > acc.1 { (i, v) } else { acc },
        );
    if !vectors {
        return (smax, Vec::new(), Vec::new());
    }
    let u = svd
        .u
        .as_ref()
        .map_or_else(Vec::new, |u| u.column(imax).iter().cloned().collect());
    let v = svd.v_t.as_ref().map_or_else(Vec::new, |vt| {
        vt.row(imax).iter().map(|x| x.conj()).collect()
    });
    (smax, u, v)
}

/// Closed-loop stability from the poles of the interconnection; returns the spectral abscissa (continuous)
/// or radius (discrete), infinite when the loop is not well posed.
fn closed_loop_abscissa(pl: &GenPlant, bv: &BlockValue) -> Result<(f64, Vec<C64>)> {
    let (n, nk) = (pl.sys.order(), bv.sys.a().nrows());
    let (nw, nz, ny) = (pl.nw, pl.nz, pl.ny);
    let b2 = pl.sys.b().columns(nw, 1);
    let c2 = pl.sys.c().rows(nz, ny);
    let d22 = pl.sys.d().view((nz, nw), (ny, 1));
    let r = 1.0 - (bv.sys.d() * d22)[(0, 0)];
    if r.abs() < 1e-12 {
        return Ok((f64::INFINITY, Vec::new()));
    }
    // R = (I - D22 Dk)^-1 = I + D22 Dk / r
    let rr = DMatrix::<f64>::identity(ny, ny) + d22 * bv.sys.d() / r;
    let mut acl = DMatrix::<f64>::zeros(n + nk, n + nk);
    acl.view_mut((0, 0), (n, n))
        .copy_from(&(pl.sys.a() + b2 * bv.sys.d() * &rr * c2));
    if nk > 0 {
        acl.view_mut((0, n), (n, nk))
            .copy_from(&(b2 * bv.sys.c() / r));
        acl.view_mut((n, 0), (nk, n))
            .copy_from(&(bv.sys.b() * &rr * c2));
        acl.view_mut((n, n), (nk, nk))
            .copy_from(&(bv.sys.a() + bv.sys.b() * d22 * bv.sys.c() / r));
    }
    if acl.iter().any(|v| !v.is_finite()) {
        return Ok((f64::INFINITY, Vec::new()));
    }
    let ev = eigenvalues(&acl)?;
    let a = match pl.dt() {
        None => ev.iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max),
        Some(_) => ev.iter().map(|l| l.norm()).fold(0.0, f64::max),
    };
    Ok((a, ev))
}

/// Lightly damped closed-loop poles as (frequency rad/s, damping ratio): their resonance can fall between
/// grid points, so the peak search also looks there.
fn resonances(ev: &[C64], dt: Option<f64>) -> Vec<(f64, f64)> {
    ev.iter()
        .filter_map(|&l| {
            let s = match dt {
                None => l,
                Some(t) => {
                    if l.norm() == 0.0 {
                        return None;
                    }
                    l.ln() / t
                }
            };
            let zeta = -s.re / s.norm();
            (s.im > 0.0 && zeta < 0.5).then_some((s.im, zeta.max(0.0)))
        })
        .collect()
}

/// A loop constraint's transfer function of the loop gain L (broken at the plant input, L = -K P22).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopKind {
    /// S = 1 / (1 + L)
    Sensitivity,
    /// T = L / (1 + L)
    Complementary,
    /// S - T = (1 - L) / (1 + L): its peak is 2 / (balanced disk margin)
    Disk,
}

impl LoopKind {
    fn value(self, l: C64) -> C64 {
        let one = C64::new(1.0, 0.0);
        match self {
            LoopKind::Sensitivity => one / (one + l),
            LoopKind::Complementary => l / (one + l),
            LoopKind::Disk => (one - l) / (one + l),
        }
    }

    /// d value / d L
    fn derivative(self, l: C64) -> C64 {
        let one = C64::new(1.0, 0.0);
        let q = one / ((one + l) * (one + l));
        match self {
            LoopKind::Sensitivity => -q,
            LoopKind::Complementary => q,
            LoopKind::Disk => -2.0 * q,
        }
    }
}

/// A hard constraint max over omega <= omega_max of |h(L(j omega))| <= bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConstraint {
    pub kind: LoopKind,
    pub bound: f64,
    pub omega_max: f64,
}

impl LoopConstraint {
    pub fn new(kind: LoopKind, bound: f64, omega_max: f64) -> Result<Self> {
        if !(bound > 0.0 && bound.is_finite()) {
            return invalid(format!(
                "constraint bound must be positive and finite, got {bound}"
            ));
        }
        if omega_max.is_nan() || omega_max <= 0.0 {
            return invalid(format!(
                "constraint omega_max must be positive (rad/s), got {omega_max}"
            ));
        }
        Ok(Self {
            kind,
            bound,
            omega_max,
        })
    }
}

/// The loop gain at the plant input, L = -K P22 (scalar: one control input).
fn loop_gain(p: &[C64], pl: &GenPlant, k: &[C64]) -> C64 {
    let m = pl.nw + 1;
    -(0..pl.ny)
        .map(|j| k[j] * p[(pl.nz + j) * m + pl.nw])
        .sum::<C64>()
}

/// dK/dtheta_q (1 x ny each) at s: dC X + Y dA X + Y dB + dD with X = (sI - A)^-1 B, Y = C (sI - A)^-1.
fn block_derivatives(bv: &BlockValue, s: C64, bf: &BlockFreq) -> Result<Vec<Vec<C64>>> {
    let nk = bv.sys.a().nrows();
    let ny = bv.sys.b().ncols();
    let mut x = vec![C64::new(0.0, 0.0); nk * ny];
    for j in 0..ny {
        let mut mm: Vec<C64> = (0..nk * nk)
            .map(|q| {
                let (r, c) = (q / nk, q % nk);
                (if r == c { s } else { C64::new(0.0, 0.0) }) - bv.sys.a()[(r, c)]
            })
            .collect();
        let mut col: Vec<C64> = (0..nk).map(|i| C64::new(bv.sys.b()[(i, j)], 0.0)).collect();
        if nk > 0 && !solve_in_place(nk, &mut mm, &mut col) {
            return Err(QuadError::Numerical(
                "controller pole at the peak frequency".into(),
            ));
        }
        for i in 0..nk {
            x[i * ny + j] = col[i];
        }
    }
    Ok((0..bv.da.len())
        .map(|q| {
            let (da, db, dc, dd) = (&bv.da[q], &bv.db[q], &bv.dc[q], &bv.dd[q]);
            let mut yda = vec![C64::new(0.0, 0.0); nk];
            for (c, yc) in yda.iter_mut().enumerate() {
                for r in 0..nk {
                    *yc += bf.y[r] * da[(r, c)];
                }
            }
            (0..ny)
                .map(|j| {
                    let mut d = C64::new(dd[(0, j)], 0.0);
                    for i in 0..nk {
                        d += (yda[i] + dc[(0, i)]) * x[i * ny + j] + bf.y[i] * db[(i, j)];
                    }
                    d
                })
                .collect()
        })
        .collect())
}

/// Peak over the grid points <= `wmax` of `f(P(j w), w)`, refined by golden-section search around the top
/// local maxima and the resonances; returns (peak, frequency).
fn peak_search<F>(
    pg: &PlantGrid,
    res: &[(f64, f64)],
    wmax: f64,
    scratch: &mut Scratch,
    f: F,
) -> Result<(f64, f64)>
where
    F: Fn(&[C64], f64, &mut Scratch) -> Result<f64>,
{
    let pl = &pg.plant;
    let n = pg.omega.iter().take_while(|&&w| w <= wmax).count();
    if n == 0 {
        return Ok((0.0, pg.omega[0]));
    }
    let mut sig = Vec::with_capacity(n);
    for (w, p) in pg.omega.iter().zip(&pg.resp).take(n) {
        sig.push(f(p, *w, scratch)?);
    }
    let top = sig.iter().cloned().fold(0.0, f64::max);
    let mut best = (
        top,
        pg.omega[sig.iter().position(|&v| v == top).unwrap_or(0)],
    );
    let mut cands: Vec<usize> = (0..n)
        .filter(|&i| {
            sig[i] >= 0.95 * top
                && (i == 0 || sig[i] >= sig[i - 1])
                && (i == n - 1 || sig[i] >= sig[i + 1])
        })
        .collect();
    cands.sort_by(|&a, &b| sig[b].total_cmp(&sig[a]));
    cands.truncate(4);
    let whi = pg.omega[n - 1].min(wmax);
    let wlo = pg.omega[0];
    let mut brackets: Vec<(f64, f64)> = cands
        .iter()
        .filter(|&&i| i > 0 && i + 1 < pg.omega.len())
        .map(|&i| {
            (
                pg.omega[i - 1].ln(),
                pg.omega[i + 1].min(whi.max(pg.omega[i])).ln(),
            )
        })
        .collect();
    for &(w, zeta) in res {
        if w > wlo && w < whi {
            let half = (3.0 * zeta).clamp(1e-4, 0.2);
            brackets.push(((w.ln() - half).max(wlo.ln()), (w.ln() + half).min(whi.ln())));
        }
    }
    let eval = |t: f64, scratch: &mut Scratch| -> Result<f64> {
        let w = t.exp();
        let p = pl.response(w)?;
        f(&p, w, scratch)
    };
    for (a0, b0) in brackets {
        if b0 <= a0 {
            continue;
        }
        let never = |_: f64, _: f64| false;
        let (tx, fx) = golden_section(|t| eval(t, scratch), a0, b0, 24, never, |f1, f2| f1 > f2)?;
        if fx > best.0 {
            best = (fx, tx.exp());
        }
    }
    Ok(best)
}

/// A fixed-structure H-inf problem: plants on their grids, the tunable block and its bounds.
#[derive(Debug, Clone)]
pub struct Problem {
    pub plants: Vec<PlantGrid>,
    pub block: TunableSs,
    pub bounds: Bounds,
    pub names: Vec<String>,
    /// Hard loop constraints, enforced by the exact penalty `penalty * max(0, worst ratio - 1)`.
    pub constraints: Vec<LoopConstraint>,
    pub penalty: f64,
}

/// Options of [`Problem::solve`].
#[derive(Debug, Clone, Copy)]
pub struct SolveOptions {
    pub bfgs: BfgsOptions,
    /// Standard deviation of the random starts around x0 in the transformed variables (a factor
    /// exp(spread) on a positive gain).
    pub spread: f64,
    pub seed: u64,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            bfgs: BfgsOptions::default(),
            spread: 1.0,
            seed: 0,
        }
    }
}

/// The outcome of one start.
#[derive(Debug, Clone)]
pub struct StartResult {
    pub index: u64,
    pub start: Vec<f64>,
    pub theta: Vec<f64>,
    /// Worst-case norm over the plants (inf when the start did not stabilise every plant).
    pub f: f64,
    pub iterations: usize,
    pub evaluations: usize,
    pub reason: String,
}

impl Problem {
    pub fn new(
        plants: Vec<PlantGrid>,
        block: TunableSs,
        bounds: Bounds,
        names: Vec<String>,
    ) -> Result<Self> {
        if plants.is_empty() {
            return invalid("plants: at least one plant is needed");
        }
        if block.nu != 1 {
            return invalid(format!(
                "structure: the tunable block must have one output (one control input), it has {}",
                block.nu
            ));
        }
        if bounds.len() != block.n_params() || names.len() != block.n_params() {
            return invalid("structure: bounds and names need one entry per parameter");
        }
        for (i, pg) in plants.iter().enumerate() {
            let p = &pg.plant;
            if p.nu != block.nu || p.ny != block.ny {
                return invalid(format!(
                    "plants[{i}] has {} controls and {} measurements, the structure {} outputs and {} inputs",
                    p.nu, p.ny, block.nu, block.ny
                ));
            }
            if p.nw != plants[0].plant.nw || p.nz != plants[0].plant.nz {
                return invalid(format!(
                    "plants[{i}] has other w/z dimensions than plants[0]"
                ));
            }
            if p.dt() != plants[0].plant.dt() {
                return invalid(format!(
                    "plants[{i}] has another sample time than plants[0]"
                ));
            }
        }
        Ok(Self {
            plants,
            block,
            bounds,
            names,
            constraints: Vec::new(),
            penalty: 10.0,
        })
    }

    /// Peak of sigma_max(T(j omega)) on one plant (and of every loop constraint): grid sweep, golden-section
    /// refinement around the grid's top local maxima and the lightly damped closed-loop poles, gradients at
    /// the winners when `grad`.
    fn eval_plant(&self, pg: &PlantGrid, bv: &BlockValue, grad: bool) -> Result<PlantEval> {
        let pl = &pg.plant;
        let (abscissa, poles) = closed_loop_abscissa(pl, bv)?;
        let stable = match pl.dt() {
            None => abscissa < 0.0,
            Some(_) => abscissa < 1.0,
        };
        let nc = self.constraints.len();
        if !stable {
            return Ok(PlantEval {
                norm: f64::INFINITY,
                omega: f64::NAN,
                stable,
                abscissa,
                grad: Vec::new(),
                constraints: vec![f64::INFINITY; nc],
                constraint_grads: Vec::new(),
            });
        }
        let mut scratch = Scratch {
            m: Vec::new(),
            y: Vec::new(),
        };
        let res = resonances(&poles, pl.dt());
        // channel None: the stacked norm; Some(c): loop constraint c
        let value = |ch: Option<usize>, p: &[C64], w: f64, scratch: &mut Scratch| -> Option<f64> {
            let bf = block_at(bv, pl.point(w), scratch)?;
            match ch {
                None => {
                    let (t, _, _) = closed(p, pl, &bf.k)?;
                    Some(sigma(&t, pl.nz, pl.nw, false).0)
                }
                Some(c) => {
                    let lc = &self.constraints[c];
                    let l = loop_gain(p, pl, &bf.k);
                    Some(lc.kind.value(l).norm() / lc.bound)
                }
            }
        };
        let mut peaks = Vec::with_capacity(nc + 1);
        for ch in std::iter::once(None).chain((0..nc).map(Some)) {
            let wmax = ch.map_or(f64::INFINITY, |c| self.constraints[c].omega_max);
            let pk = peak_search(pg, &res, wmax, &mut scratch, |p, w, s| {
                Ok(value(ch, p, w, s).unwrap_or(0.0))
            })?;
            peaks.push(pk);
        }
        let (norm, omega) = peaks[0];
        let mut g = Vec::new();
        let mut cg = Vec::new();
        if grad {
            g = self.gradient_at(pg, bv, omega, None, &mut scratch)?;
            for (c, &(_, w)) in peaks.iter().enumerate().skip(1) {
                cg.push(self.gradient_at(pg, bv, w, Some(c - 1), &mut scratch)?);
            }
        }
        Ok(PlantEval {
            norm,
            omega,
            stable,
            abscissa,
            grad: g,
            constraints: peaks[1..].iter().map(|p| p.0).collect(),
            constraint_grads: cg,
        })
    }

    /// d (channel peak) / d theta at frequency `w` (rad/s): the stacked norm (`ch` None) or loop constraint.
    fn gradient_at(
        &self,
        pg: &PlantGrid,
        bv: &BlockValue,
        w: f64,
        ch: Option<usize>,
        scratch: &mut Scratch,
    ) -> Result<Vec<f64>> {
        let pl = &pg.plant;
        let (nw, nz, ny) = (pl.nw, pl.nz, pl.ny);
        let m = nw + 1;
        let s = pl.point(w);
        let p = pl.response(w)?;
        let bf = block_at(bv, s, scratch)
            .ok_or_else(|| QuadError::Numerical("controller pole at the peak frequency".into()))?;
        let dk = block_derivatives(bv, s, &bf)?;
        let np = self.block.n_params();
        let mut g = vec![0.0; np];
        match ch {
            None => {
                let (t, rho, kp21) = closed(&p, pl, &bf.k).ok_or_else(|| {
                    QuadError::Numerical("loop not well posed at the peak frequency".into())
                })?;
                let (_, u, v) = sigma(&t, nz, nw, true);
                // d sigma = Re(u^H P12 rho dK (P21 + P22 rho K P21) v)
                let mut left = C64::new(0.0, 0.0);
                for i in 0..nz {
                    left += u[i].conj() * p[i * m + nw];
                }
                left *= rho;
                let kp21v: C64 = (0..nw).map(|c| kp21[c] * v[c]).sum();
                let right: Vec<C64> = (0..ny)
                    .map(|j| {
                        let p21v: C64 = (0..nw).map(|c| p[(nz + j) * m + c] * v[c]).sum();
                        p21v + p[(nz + j) * m + nw] * rho * kp21v
                    })
                    .collect();
                for (gq, dkq) in g.iter_mut().zip(&dk) {
                    let acc: C64 = dkq.iter().zip(&right).map(|(a, b)| a * b).sum();
                    *gq = (left * acc).re;
                }
            }
            Some(c) => {
                let lc = &self.constraints[c];
                let l = loop_gain(&p, pl, &bf.k);
                let h = lc.kind.value(l);
                let dh = lc.kind.derivative(l);
                let hn = h.norm();
                if hn == 0.0 {
                    return Ok(g);
                }
                for (gq, dkq) in g.iter_mut().zip(&dk) {
                    // L = -K P22: dL = -dK P22
                    let dl: C64 = -(0..ny).map(|j| dkq[j] * p[(nz + j) * m + nw]).sum::<C64>();
                    *gq = (h.conj() * dh * dl).re / hn / lc.bound;
                }
            }
        }
        Ok(g)
    }

    /// Every plant evaluated at `theta` (in parallel over plants).
    pub fn evaluate(&self, theta: &[f64], grad: bool) -> Result<Vec<PlantEval>> {
        // the plants share one time base (checked by `new`), the block runs on it
        let bv = self.block.eval(theta, self.plants[0].plant.sys.time())?;
        self.plants
            .par_iter()
            .map(|pg| self.eval_plant(pg, &bv, grad))
            .collect()
    }

    /// Worst case over the plants and its gradient (theta space); inf when some loop is unstable.
    pub fn objective(&self, theta: &[f64]) -> Result<(f64, Vec<f64>)> {
        let ev = match self.evaluate(theta, true) {
            Ok(ev) => ev,
            // a parameter point where an expression breaks down (e.g. a division by zero) is outside the
            // feasible set, as an unstable loop is
            Err(QuadError::InvalidInput(_)) => return Ok((f64::INFINITY, vec![0.0; theta.len()])),
            Err(e) => return Err(e),
        };
        let (i, worst) = ev
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |acc, (i, e)| {
                if e.norm > acc.1 {
                    (i, e.norm)
                } else {
                    acc
                }
            });
        if !worst.is_finite() {
            return Ok((f64::INFINITY, vec![0.0; theta.len()]));
        }
        let mut f = worst;
        let mut g = ev[i].grad.clone();
        // exact penalty on the worst violated loop constraint (over plants and constraints)
        let mut viol = (0.0, 0, 0);
        for (pi, e) in ev.iter().enumerate() {
            for (c, &r) in e.constraints.iter().enumerate() {
                if r - 1.0 > viol.0 {
                    viol = (r - 1.0, pi, c);
                }
            }
        }
        if viol.0 > 0.0 {
            f += self.penalty * viol.0;
            for (gq, cq) in g.iter_mut().zip(&ev[viol.1].constraint_grads[viol.2]) {
                *gq += self.penalty * cq;
            }
        }
        Ok((f, g))
    }

    /// The same objective in the transformed variables z.
    fn objective_z(&self, z: &[f64]) -> Result<(f64, Vec<f64>)> {
        // beyond |z| = 40 a log-scaled gain is off by a factor 1e17: outside any meaningful design (and such
        // entries make the closed-loop eigenvalue problem badly scaled)
        if z.iter().any(|v| v.is_nan() || v.abs() > 40.0) {
            return Ok((f64::INFINITY, vec![0.0; z.len()]));
        }
        let (th, dj) = self.bounds.to_theta(z);
        let (f, g) = self.objective(&th)?;
        Ok((f, g.iter().zip(&dj).map(|(a, b)| a * b).collect()))
    }

    /// Checks that `x0` stabilises every plant; the error names the first plant it does not.
    pub fn check_start(&self, x0: &[f64]) -> Result<()> {
        self.bounds.to_z(x0, "x0", &self.names)?;
        let ev = self.evaluate(x0, false)?;
        if let Some((i, e)) = ev.iter().enumerate().find(|(_, e)| !e.stable) {
            let what = if self.plants[i].plant.dt().is_some() {
                "spectral radius"
            } else {
                "spectral abscissa"
            };
            return invalid(format!(
                "x0 does not stabilise plants[{i}] (closed-loop {what} {:.4}): give a stabilising start",
                e.abscissa
            ));
        }
        Ok(())
    }

    /// Runs the starts with the given indices (0: x0 itself; k > 0: x0 perturbed by the seeded sub-stream k),
    /// in parallel. Each start's result depends only on (x0, seed, k), so any split of the indices (local or
    /// over a cluster) gives the same results.
    pub fn solve(
        &self,
        x0: &[f64],
        starts: &[u64],
        opts: &SolveOptions,
    ) -> Result<Vec<StartResult>> {
        self.check_start(x0)?;
        let z0 = self.bounds.to_z(x0, "x0", &self.names)?;
        starts
            .par_iter()
            .map(|&k| {
                let mut z = z0.clone();
                if k > 0 {
                    let mut rng = Rng::substream(opts.seed, k);
                    for zi in z.iter_mut() {
                        *zi += opts.spread * rng.normal();
                    }
                }
                let (start, _) = self.bounds.to_theta(&z);
                let (f0, _) = self.objective_z(&z)?;
                if !f0.is_finite() {
                    return Ok(StartResult {
                        index: k,
                        theta: start.clone(),
                        start,
                        f: f64::INFINITY,
                        iterations: 0,
                        evaluations: 1,
                        reason: "unstable start".into(),
                    });
                }
                let r = bfgs(|z| self.objective_z(z), &z, &opts.bfgs)?;
                let (theta, _) = self.bounds.to_theta(&r.x);
                Ok(StartResult {
                    index: k,
                    start,
                    theta,
                    f: r.f,
                    iterations: r.iterations,
                    evaluations: r.evaluations,
                    reason: r.reason.into(),
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::tunable::{Op, Tape};

    /// Mixed sensitivity of G = 1 / (s + 1) with Ws = 0.5 / (s + 0.01), Wu = 0.1: states [xg, xs].
    fn plant() -> GenPlant {
        // xg' = -xg + u; xs' = -0.01 xs + (w - xg); z1 = 0.5 xs; z2 = 0.1 u; y = w - xg
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, -1.0, -0.01]);
        let b = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1.0, 0.0]);
        let c = DMatrix::from_row_slice(3, 2, &[0.0, 0.5, 0.0, 0.0, -1.0, 0.0]);
        let d = DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 0.0, 0.1, 1.0, 0.0]);
        GenPlant::new(a, b, c, d, 1, 1, None).unwrap()
    }

    /// PI: x' = e, u = ki x + kp e.
    fn pi_block() -> TunableSs {
        let tape = Tape::new(vec![Op::Param(0), Op::Param(1), Op::Const(1.0)], 2).unwrap();
        TunableSs::new(
            tape,
            1,
            1,
            1,
            [vec![None], vec![Some(2)], vec![Some(1)], vec![Some(0)]],
        )
        .unwrap()
    }

    fn problem_with(lower: f64) -> Problem {
        let p = plant();
        let grid = p.default_grid(40).unwrap();
        let names = vec!["kp".to_string(), "ki".to_string()];
        let bounds = Bounds::new(
            vec![lower, lower],
            vec![f64::INFINITY, f64::INFINITY],
            &names,
        )
        .unwrap();
        Problem::new(
            vec![PlantGrid::new(p, grid).unwrap()],
            pi_block(),
            bounds,
            names,
        )
        .unwrap()
    }

    fn problem() -> Problem {
        problem_with(0.0)
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let pr = problem();
        let th = [2.0, 3.0];
        let (f, g) = pr.objective(&th).unwrap();
        assert!(f.is_finite());
        for q in 0..2 {
            let h = 1e-6 * th[q];
            let mut tp = th;
            tp[q] += h;
            let mut tm = th;
            tm[q] -= h;
            let fd = (pr.objective(&tp).unwrap().0 - pr.objective(&tm).unwrap().0) / (2.0 * h);
            assert!(
                (fd - g[q]).abs() < 1e-5 * (1.0 + fd.abs()),
                "param {q}: {fd} vs {}",
                g[q]
            );
        }
    }

    #[test]
    fn unstable_start_is_an_error_and_starts_are_deterministic() {
        // kp = -3 is positive feedback: unstable
        let free = problem_with(f64::NEG_INFINITY);
        let (f, _) = free.objective(&[-3.0, 0.1]).unwrap();
        assert!(f.is_infinite());
        let msg = format!("{:?}", free.check_start(&[-3.0, 0.1]).unwrap_err());
        assert!(msg.contains("does not stabilise plants[0]"), "{msg}");
        let pr = problem();
        let opts = SolveOptions::default();
        let a = pr.solve(&[1.0, 1.0], &[0, 1, 2], &opts).unwrap();
        let b = pr.solve(&[1.0, 1.0], &[2, 0], &opts).unwrap();
        assert_eq!(a[2].theta, b[0].theta);
        assert_eq!(a[0].theta, b[1].theta);
        assert!(a[0].f < pr.objective(&[1.0, 1.0]).unwrap().0);
    }
}
