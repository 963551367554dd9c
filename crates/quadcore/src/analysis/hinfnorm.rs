//! H-infinity (L-infinity) norm of a state-space system by the Boyd-Balakrishnan / Bruinsma-Steinbuch
//! two-step algorithm: a lower bound from frequency evaluations, then the imaginary-axis eigenvalues of the
//! Hamiltonian at a level slightly above it give the frequency intervals where the largest singular value
//! exceeds that level; their midpoints raise the lower bound. Quadratic convergence, a handful of iterations.
//!
//! Discrete systems are mapped to continuous ones by the bilinear map z = (1 + s) / (1 - s), which keeps the
//! norm and maps the unit circle onto the imaginary axis (theta = 2 atan(omega)).

use nalgebra::{Complex, DMatrix};

use crate::error::{invalid, QuadError, Result};

type C64 = Complex<f64>;

/// The result of [`hinfnorm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfNorm {
    /// sup over frequency of the largest singular value (infinite for poles on the stability boundary).
    pub norm: f64,
    /// Frequency of the peak, rad/s (rad/s of physical time for discrete systems; `inf` when the peak is the
    /// feed-through at infinite frequency of a continuous system).
    pub omega: f64,
    /// All poles strictly inside the stability region (then `norm` is the H-inf norm, else the L-inf norm).
    pub stable: bool,
}

/// A real state-space model x' = A x + B u, y = C x + D u (continuous) or x[k+1] = ... (discrete).
#[derive(Debug, Clone)]
pub struct StateSpace {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

impl StateSpace {
    /// Checks the shapes and finiteness of the four matrices.
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>, c: DMatrix<f64>, d: DMatrix<f64>) -> Result<Self> {
        let n = a.nrows();
        if a.ncols() != n {
            return invalid(format!("A must be square, got {}x{}", n, a.ncols()));
        }
        if b.nrows() != n {
            return invalid(format!(
                "B must have {n} rows (the order of A), got {}",
                b.nrows()
            ));
        }
        if c.ncols() != n {
            return invalid(format!(
                "C must have {n} columns (the order of A), got {}",
                c.ncols()
            ));
        }
        if d.nrows() != c.nrows() || d.ncols() != b.ncols() {
            return invalid(format!(
                "D must be {}x{} (outputs x inputs), got {}x{}",
                c.nrows(),
                b.ncols(),
                d.nrows(),
                d.ncols()
            ));
        }
        if d.nrows() == 0 || d.ncols() == 0 {
            return invalid("the system needs at least one input and one output");
        }
        for (name, m) in [("A", &a), ("B", &b), ("C", &c), ("D", &d)] {
            if m.iter().any(|v| !v.is_finite()) {
                return invalid(format!("{name} has a non-finite entry"));
            }
        }
        Ok(Self { a, b, c, d })
    }

    fn order(&self) -> usize {
        self.a.nrows()
    }

    /// G(s) = C (s I - A)^-1 B + D at a complex point.
    pub fn eval(&self, s: C64) -> Result<DMatrix<C64>> {
        let n = self.order();
        let ca = self.c.map(|v| C64::new(v, 0.0));
        let mut g = self.d.map(|v| C64::new(v, 0.0));
        if n == 0 {
            return Ok(g);
        }
        let mut m = self.a.map(|v| C64::new(-v, 0.0));
        for i in 0..n {
            m[(i, i)] += s;
        }
        let rhs = self.b.map(|v| C64::new(v, 0.0));
        let x = m
            .lu()
            .solve(&rhs)
            .ok_or_else(|| QuadError::Numerical(format!("s I - A is singular at s = {s}")))?;
        g += ca * x;
        Ok(g)
    }

    /// Largest singular value of G(j omega).
    pub fn sigma_max(&self, omega: f64) -> Result<f64> {
        largest_singular_value(&self.eval(C64::new(0.0, omega))?)
    }
}

fn largest_singular_value(g: &DMatrix<C64>) -> Result<f64> {
    if g.len() == 1 {
        return Ok(g[(0, 0)].norm());
    }
    let svd =
        nalgebra::linalg::SVD::try_new_unordered(g.clone(), false, false, f64::EPSILON, 10_000)
            .ok_or_else(|| {
                QuadError::Numerical("SVD of the frequency response did not converge".into())
            })?;
    Ok(svd.singular_values.iter().cloned().fold(0.0, f64::max))
}

fn real_largest_singular_value(d: &DMatrix<f64>) -> Result<f64> {
    largest_singular_value(&d.map(|v| C64::new(v, 0.0)))
}

/// Eigenvalues of a real square matrix: balancing, Hessenberg reduction, then the Francis double-shift QR
/// iteration with exceptional shifts (EISPACK `hqr`). nalgebra's Schur iteration can stall on matrices with
/// many exact zeros and repeated eigenvalues, which closed loops of weights and controllers often are.
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<C64>> {
    let n = m.nrows();
    if n == 0 {
        return Ok(Vec::new());
    }
    if m.ncols() != n {
        return invalid(format!(
            "eigenvalues need a square matrix, got {}x{}",
            n,
            m.ncols()
        ));
    }
    if m.iter().any(|v| !v.is_finite()) {
        return invalid("the matrix has a non-finite entry");
    }
    let mut bal = m.clone();
    nalgebra::linalg::balancing::balance_parlett_reinsch(&mut bal);
    let mut h = bal.clone().hessenberg().h();
    for j in 0..n {
        for i in (j + 2)..n {
            h[(i, j)] = 0.0;
        }
    }
    match hqr(&mut h) {
        Some(ev) => Ok(ev),
        None => nalgebra::linalg::Schur::try_new(bal, f64::EPSILON, 20_000)
            .map(|s| s.complex_eigenvalues().iter().cloned().collect())
            .ok_or_else(|| {
                QuadError::Numerical("the eigenvalue iteration did not converge".into())
            }),
    }
}

fn sign(a: f64, b: f64) -> f64 {
    if b >= 0.0 {
        a.abs()
    } else {
        -a.abs()
    }
}

/// Eigenvalues of an upper Hessenberg matrix (destroyed), None if the iteration does not converge.
fn hqr(a: &mut DMatrix<f64>) -> Option<Vec<C64>> {
    let n = a.nrows();
    let mut wr = vec![0.0; n];
    let mut wi = vec![0.0; n];
    let mut anorm = 0.0;
    for i in 0..n {
        for j in i.saturating_sub(1)..n {
            anorm += a[(i, j)].abs();
        }
    }
    let mut nn = n as isize - 1;
    let mut t = 0.0;
    while nn >= 0 {
        let nu = nn as usize;
        let mut its = 0;
        loop {
            let (mut p, mut q, mut r): (f64, f64, f64);
            // a single small subdiagonal element splits the matrix
            let mut l = nu;
            while l >= 1 {
                let mut s = a[(l - 1, l - 1)].abs() + a[(l, l)].abs();
                if s == 0.0 {
                    s = anorm;
                }
                if a[(l, l - 1)].abs() + s == s {
                    a[(l, l - 1)] = 0.0;
                    break;
                }
                l -= 1;
            }
            let mut x = a[(nu, nu)];
            if l == nu {
                wr[nu] = x + t;
                wi[nu] = 0.0;
                nn -= 1;
                break;
            }
            let mut y = a[(nu - 1, nu - 1)];
            let mut w = a[(nu, nu - 1)] * a[(nu - 1, nu)];
            if l == nu - 1 {
                p = 0.5 * (y - x);
                q = p * p + w;
                let mut z = q.abs().sqrt();
                x += t;
                if q >= 0.0 {
                    z = p + sign(z, p);
                    wr[nu - 1] = x + z;
                    wr[nu] = x + z;
                    if z != 0.0 {
                        wr[nu] = x - w / z;
                    }
                    wi[nu - 1] = 0.0;
                    wi[nu] = 0.0;
                } else {
                    wr[nu - 1] = x + p;
                    wr[nu] = x + p;
                    wi[nu - 1] = -z;
                    wi[nu] = z;
                }
                nn -= 2;
                break;
            }
            if its >= 200 {
                return None;
            }
            if its > 0 && its % 10 == 0 {
                // exceptional shift breaks cycles of the standard one
                t += x;
                for i in 0..=nu {
                    a[(i, i)] -= x;
                }
                let s = a[(nu, nu - 1)].abs() + a[(nu - 1, nu - 2)].abs();
                x = 0.75 * s;
                y = x;
                w = -0.4375 * s * s;
            }
            its += 1;
            // form the shift and look for two consecutive small subdiagonal elements
            let mut m = nu - 2;
            loop {
                let z = a[(m, m)];
                let rr = x - z;
                let ss = y - z;
                p = (rr * ss - w) / a[(m + 1, m)] + a[(m, m + 1)];
                q = a[(m + 1, m + 1)] - z - rr - ss;
                r = a[(m + 2, m + 1)];
                let s = p.abs() + q.abs() + r.abs();
                p /= s;
                q /= s;
                r /= s;
                if m == l {
                    break;
                }
                let u = a[(m, m - 1)].abs() * (q.abs() + r.abs());
                let v = p.abs() * (a[(m - 1, m - 1)].abs() + z.abs() + a[(m + 1, m + 1)].abs());
                if u + v == v {
                    break;
                }
                m -= 1;
            }
            for i in (m + 2)..=nu {
                a[(i, i - 2)] = 0.0;
                if i != m + 2 {
                    a[(i, i - 3)] = 0.0;
                }
            }
            // double QR step on rows l..nn and columns m..nn
            let mut k = m;
            while k < nu {
                if k != m {
                    p = a[(k, k - 1)];
                    q = a[(k + 1, k - 1)];
                    r = 0.0;
                    if k != nu - 1 {
                        r = a[(k + 2, k - 1)];
                    }
                    x = p.abs() + q.abs() + r.abs();
                    if x != 0.0 {
                        p /= x;
                        q /= x;
                        r /= x;
                    }
                }
                let s = sign((p * p + q * q + r * r).sqrt(), p);
                if s != 0.0 {
                    if k == m {
                        if l != m {
                            a[(k, k - 1)] = -a[(k, k - 1)];
                        }
                    } else {
                        a[(k, k - 1)] = -s * x;
                    }
                    p += s;
                    x = p / s;
                    y = q / s;
                    let z = r / s;
                    q /= p;
                    r /= p;
                    for j in k..=nu {
                        let mut pp = a[(k, j)] + q * a[(k + 1, j)];
                        if k != nu - 1 {
                            pp += r * a[(k + 2, j)];
                            a[(k + 2, j)] -= pp * z;
                        }
                        a[(k + 1, j)] -= pp * y;
                        a[(k, j)] -= pp * x;
                    }
                    let mmin = if nu < k + 3 { nu } else { k + 3 };
                    for i in l..=mmin {
                        let mut pp = x * a[(i, k)] + y * a[(i, k + 1)];
                        if k != nu - 1 {
                            pp += z * a[(i, k + 2)];
                            a[(i, k + 2)] -= pp * r;
                        }
                        a[(i, k + 1)] -= pp * q;
                        a[(i, k)] -= pp;
                    }
                }
                k += 1;
            }
        }
    }
    Some(
        wr.into_iter()
            .zip(wi)
            .map(|(re, im)| C64::new(re, im))
            .collect(),
    )
}

/// The Hamiltonian whose imaginary eigenvalues j w are the frequencies where G(j w) has singular value gamma
/// (gamma > sigma_max(D)).
fn hamiltonian(sys: &StateSpace, gamma: f64) -> Result<DMatrix<f64>> {
    let (a, b, c, d) = (&sys.a, &sys.b, &sys.c, &sys.d);
    let n = a.nrows();
    let g2 = gamma * gamma;
    let r = d.transpose() * d - DMatrix::identity(d.ncols(), d.ncols()) * g2;
    let s = d * d.transpose() - DMatrix::identity(d.nrows(), d.nrows()) * g2;
    let ri = r
        .try_inverse()
        .ok_or_else(|| QuadError::Numerical("D'D - gamma^2 I is singular".into()))?;
    let si = s
        .try_inverse()
        .ok_or_else(|| QuadError::Numerical("DD' - gamma^2 I is singular".into()))?;
    let bri = b * &ri;
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n))
        .copy_from(&(a - &bri * d.transpose() * c));
    h.view_mut((0, n), (n, n))
        .copy_from(&(&bri * b.transpose() * (-gamma)));
    h.view_mut((n, 0), (n, n))
        .copy_from(&(c.transpose() * &si * c * gamma));
    h.view_mut((n, n), (n, n))
        .copy_from(&(-a.transpose() + c.transpose() * d * ri * b.transpose()));
    Ok(h)
}

/// Frequency response in Hessenberg coordinates: G(s) = C Q (s I - H)^-1 Q' B + D, O(n^2) per point.
struct FreqEval {
    h: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
}

impl FreqEval {
    fn new(sys: &StateSpace) -> Self {
        let n = sys.order();
        if n == 0 {
            return Self {
                h: sys.a.clone(),
                b: sys.b.clone(),
                c: sys.c.clone(),
                d: sys.d.clone(),
            };
        }
        let hess = sys.a.clone().hessenberg();
        let (q, mut h) = hess.unpack();
        for j in 0..n {
            for i in (j + 2)..n {
                h[(i, j)] = 0.0;
            }
        }
        Self {
            b: q.transpose() * &sys.b,
            c: &sys.c * &q,
            h,
            d: sys.d.clone(),
        }
    }

    fn eval(&self, s: C64) -> Result<DMatrix<C64>> {
        let n = self.h.nrows();
        let mut g = self.d.map(|v| C64::new(v, 0.0));
        if n == 0 {
            return Ok(g);
        }
        let mut m = self.h.map(|v| C64::new(-v, 0.0));
        for i in 0..n {
            m[(i, i)] += s;
        }
        let mut x = self.b.map(|v| C64::new(v, 0.0));
        let nrhs = x.ncols();
        // Gaussian elimination with partial pivoting: only one subdiagonal entry per column
        for k in 0..n.saturating_sub(1) {
            if m[(k + 1, k)].norm() > m[(k, k)].norm() {
                m.swap_rows(k, k + 1);
                x.swap_rows(k, k + 1);
            }
            let piv = m[(k, k)];
            if piv.norm() == 0.0 {
                continue;
            }
            let f = m[(k + 1, k)] / piv;
            if f.norm() != 0.0 {
                for j in k..n {
                    let v = m[(k, j)];
                    m[(k + 1, j)] -= f * v;
                }
                for j in 0..nrhs {
                    let v = x[(k, j)];
                    x[(k + 1, j)] -= f * v;
                }
            }
        }
        for j in 0..nrhs {
            for i in (0..n).rev() {
                let mut acc = x[(i, j)];
                for k in (i + 1)..n {
                    acc -= m[(i, k)] * x[(k, j)];
                }
                let piv = m[(i, i)];
                if piv.norm() == 0.0 {
                    return Err(QuadError::Numerical(format!(
                        "s I - A is singular at s = {s}"
                    )));
                }
                x[(i, j)] = acc / piv;
            }
        }
        g += self.c.map(|v| C64::new(v, 0.0)) * x;
        Ok(g)
    }

    fn sigma_max(&self, omega: f64) -> Result<f64> {
        largest_singular_value(&self.eval(C64::new(0.0, omega))?)
    }
}

/// Golden-section search for the largest singular value on [lo, hi] (rad/s); returns (value, frequency).
fn golden_max(fe: &FreqEval, lo: f64, hi: f64) -> Result<(f64, f64)> {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (lo, hi);
    let mut c = b - r * (b - a);
    let mut d = a + r * (b - a);
    let (mut fc, mut fd) = (fe.sigma_max(c)?, fe.sigma_max(d)?);
    for _ in 0..60 {
        if (b - a) <= 1e-10 * b.abs().max(1e-300) {
            break;
        }
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = fe.sigma_max(c)?;
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = fe.sigma_max(d)?;
        }
    }
    Ok(if fc > fd { (fc, c) } else { (fd, d) })
}

/// Continuous-time L-inf norm: returns (norm, peak frequency) for a system without imaginary-axis poles.
fn linf_continuous(sys: &StateSpace, poles: &[C64], tol: f64) -> Result<(f64, f64)> {
    // Initial lower bound: infinite frequency, DC, the pole frequencies and a coarse log sweep between them.
    let fe = FreqEval::new(sys);
    let mut lb = real_largest_singular_value(&sys.d)?;
    let mut w_peak = f64::INFINITY;
    let mut candidates = vec![0.0];
    let mags: Vec<f64> = poles
        .iter()
        .map(|p| p.norm())
        .filter(|m| *m > 0.0)
        .collect();
    candidates.extend(poles.iter().map(|p| p.im.abs()).filter(|w| *w > 0.0));
    candidates.extend(mags.iter().cloned());
    if let (Some(lo), Some(hi)) = (
        mags.iter().cloned().reduce(f64::min),
        mags.iter().cloned().reduce(f64::max),
    ) {
        let (lo, hi) = ((lo / 10.0).log10(), (hi * 10.0).log10());
        let k = 40;
        candidates.extend((0..=k).map(|i| 10f64.powf(lo + (hi - lo) * i as f64 / k as f64)));
    }
    candidates.sort_by(|x, y| x.total_cmp(y));
    candidates.dedup();
    let mut values = Vec::with_capacity(candidates.len());
    for &w in &candidates {
        values.push(fe.sigma_max(w)?);
    }
    if let Some((i, &v)) = values.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) {
        if v > lb {
            lb = v;
            w_peak = candidates[i];
            // polish the best grid point between its neighbours: the Hamiltonian test then usually confirms
            // at once instead of taking a few midpoint rounds (each an eigenvalue problem of order 2n)
            let lo = if i > 0 { candidates[i - 1] } else { 0.0 };
            let hi = candidates
                .get(i + 1)
                .copied()
                .unwrap_or(2.0 * candidates[i]);
            let (v2, w2) = golden_max(&fe, lo, hi)?;
            if v2 > lb {
                lb = v2;
                w_peak = w2;
            }
        }
    }
    if lb == 0.0 {
        return Ok((0.0, 0.0));
    }
    for _ in 0..200 {
        let gamma = (1.0 + 2.0 * tol) * lb;
        let h = hamiltonian(sys, gamma)?;
        let scale = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut ws: Vec<f64> = eigenvalues(&h)?
            .into_iter()
            .filter(|l| l.im > 0.0 && l.re.abs() <= 1e-6 * l.norm() + 1e-14 * scale)
            .map(|l| l.im)
            .collect();
        if ws.is_empty() {
            return Ok((lb, w_peak));
        }
        ws.push(0.0);
        ws.sort_by(|x, y| x.total_cmp(y));
        let mut improved = false;
        let mut best_pair = None;
        for pair in ws.windows(2) {
            let m = 0.5 * (pair[0] + pair[1]);
            let v = fe.sigma_max(m)?;
            if v > lb * (1.0 + tol) {
                improved = true;
            }
            if v > lb {
                lb = v;
                w_peak = m;
                best_pair = Some((pair[0], pair[1]));
            }
        }
        if let Some((lo, hi)) = best_pair {
            let (v2, w2) = golden_max(&fe, lo, hi)?;
            if v2 > lb {
                lb = v2;
                w_peak = w2;
            }
        }
        // Eigenvalues flagged imaginary by the (deliberately loose) test but no interval above the level: the
        // lower bound is the peak. A loose test costs evaluations only; a tight one misses flat peaks.
        if !improved {
            return Ok((lb, w_peak));
        }
    }
    Err(QuadError::Numerical(
        "H-inf norm: the two-step iteration did not converge in 200 steps".into(),
    ))
}

/// H-inf norm of a continuous (`dt` = None) or discrete (`dt` = Some(sample time, s)) system, to relative
/// accuracy `tol` (the true norm lies in [norm, norm (1 + 2 tol)]).
pub fn hinfnorm(sys: &StateSpace, dt: Option<f64>, tol: f64) -> Result<HinfNorm> {
    if !(tol.is_finite() && tol > 0.0 && tol < 0.1) {
        return invalid(format!("tol must be in (0, 0.1), got {tol}"));
    }
    if let Some(h) = dt {
        if !(h.is_finite() && h > 0.0) {
            return invalid(format!("dt must be positive and finite, got {h}"));
        }
    }
    let poles = eigenvalues(&sys.a)?;
    let scale = 1.0 + sys.a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    match dt {
        None => {
            let on_axis = poles.iter().any(|p| p.re.abs() <= 1e-13 * scale);
            if on_axis {
                return Ok(HinfNorm {
                    norm: f64::INFINITY,
                    omega: poles
                        .iter()
                        .find(|p| p.re.abs() <= 1e-13 * scale)
                        .map_or(0.0, |p| p.im.abs()),
                    stable: false,
                });
            }
            let stable = poles.iter().all(|p| p.re < 0.0);
            let (norm, omega) = linf_continuous(sys, &poles, tol)?;
            Ok(HinfNorm {
                norm,
                omega,
                stable,
            })
        }
        Some(h) => {
            if let Some(p) = poles
                .iter()
                .find(|p| (p.norm() - 1.0).abs() <= 1e-13 * scale)
            {
                return Ok(HinfNorm {
                    norm: f64::INFINITY,
                    omega: p.arg().abs() / h,
                    stable: false,
                });
            }
            let stable = poles.iter().all(|p| p.norm() < 1.0);
            let cont = bilinear_to_continuous(sys)?;
            let cpoles = eigenvalues(&cont.a)?;
            let (norm, wc) = linf_continuous(&cont, &cpoles, tol)?;
            Ok(HinfNorm {
                norm,
                omega: 2.0 * wc.atan() / h,
                stable,
            })
        }
    }
}

/// The continuous system with G_c(s) = G_d((1 + s) / (1 - s)).
fn bilinear_to_continuous(sys: &StateSpace) -> Result<StateSpace> {
    let n = sys.order();
    let api = (&sys.a + DMatrix::identity(n, n))
        .try_inverse()
        .ok_or_else(|| QuadError::Numerical("A + I is singular (pole at z = -1)".into()))?;
    let r2 = std::f64::consts::SQRT_2;
    let a = &api * (&sys.a - DMatrix::identity(n, n));
    let b = &api * &sys.b * r2;
    let c = &sys.c * &api * r2;
    let d = &sys.d - &sys.c * &api * &sys.b;
    StateSpace::new(a, b, c, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ss(a: &[f64], b: &[f64], c: &[f64], d: f64) -> StateSpace {
        let n = b.len();
        StateSpace::new(
            DMatrix::from_row_slice(n, n, a),
            DMatrix::from_row_slice(n, 1, b),
            DMatrix::from_row_slice(1, n, c),
            DMatrix::from_element(1, 1, d),
        )
        .unwrap()
    }

    #[test]
    fn second_order_resonance_matches_closed_form() {
        // wn^2 / (s^2 + 2 zeta wn s + wn^2): peak 1 / (2 zeta sqrt(1 - zeta^2)) at wn sqrt(1 - 2 zeta^2).
        let (wn, z) = (10.0f64, 0.1f64);
        let sys = ss(
            &[0.0, 1.0, -wn * wn, -2.0 * z * wn],
            &[0.0, 1.0],
            &[wn * wn, 0.0],
            0.0,
        );
        let r = hinfnorm(&sys, None, 1e-10).unwrap();
        let exact = 1.0 / (2.0 * z * (1.0 - z * z).sqrt());
        assert!(
            (r.norm - exact).abs() < 1e-8 * exact,
            "{} vs {exact}",
            r.norm
        );
        assert!((r.omega - wn * (1.0 - 2.0 * z * z).sqrt()).abs() < 1e-3);
        assert!(r.stable);
    }

    #[test]
    fn first_order_peaks_at_dc_and_static_gain_at_infinity() {
        let lag = ss(&[-2.0], &[1.0], &[4.0], 0.0);
        let r = hinfnorm(&lag, None, 1e-10).unwrap();
        assert!((r.norm - 2.0).abs() < 1e-9 && r.omega == 0.0);
        // (s + 10) / (s + 1) has |G(0)| = 10 > |G(inf)| = 1; (s + 1) / (s + 10) peaks at infinity.
        let hp = ss(&[-10.0], &[1.0], &[-9.0], 1.0);
        let r = hinfnorm(&hp, None, 1e-10).unwrap();
        assert!((r.norm - 1.0).abs() < 1e-9 && r.omega.is_infinite());
    }

    #[test]
    fn unstable_and_marginal_systems() {
        let unstable = ss(&[1.0], &[1.0], &[1.0], 0.0);
        let r = hinfnorm(&unstable, None, 1e-10).unwrap();
        assert!(!r.stable && (r.norm - 1.0).abs() < 1e-9); // L-inf norm of 1/(s-1)
        let integrator = ss(&[0.0], &[1.0], &[1.0], 0.0);
        assert!(hinfnorm(&integrator, None, 1e-10)
            .unwrap()
            .norm
            .is_infinite());
    }

    #[test]
    fn discrete_resonance_matches_dense_sweep() {
        // z-domain second-order resonance: poles at 0.95 e^{+-j 0.3}.
        let (r0, th) = (0.95f64, 0.3f64);
        let sys = ss(
            &[2.0 * r0 * th.cos(), -r0 * r0, 1.0, 0.0],
            &[1.0, 0.0],
            &[0.0, 1.0],
            0.0,
        );
        let dt = 0.01;
        let res = hinfnorm(&sys, Some(dt), 1e-10).unwrap();
        let mut best = (0.0, 0.0);
        for i in 0..200_000 {
            let t = std::f64::consts::PI * i as f64 / 200_000.0;
            let z = C64::new(t.cos(), t.sin());
            let v = sys.eval(z).unwrap()[(0, 0)].norm();
            if v > best.0 {
                best = (v, t / dt);
            }
        }
        assert!(
            (res.norm - best.0).abs() < 1e-6 * best.0,
            "{} vs {}",
            res.norm,
            best.0
        );
        assert!((res.omega - best.1).abs() < 0.05);
        assert!(res.stable);
    }

    #[test]
    fn mimo_two_peaks() {
        // diag(1/(s^2 + 0.2 s + 1), 3/(s + 1)): peaks 5.025 at about 1 rad/s and 3 at DC.
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, -1.0, -0.2, 0.0, 0.0, 0.0, -1.0]);
        let b = DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 0.0, 3.0]);
        let d = DMatrix::zeros(2, 2);
        let sys = StateSpace::new(a, b, c, d).unwrap();
        let r = hinfnorm(&sys, None, 1e-10).unwrap();
        let exact = 1.0 / (2.0 * 0.1 * (1.0f64 - 0.01).sqrt());
        assert!((r.norm - exact).abs() < 1e-8 * exact);
    }

    #[test]
    fn eigenvalues_of_a_hard_closed_loop_matrix() {
        // companion matrix of (s + 1)^3 (s^2 + 4) (s + 1000)^2: a triple root, an imaginary pair, a wide range
        let mut poly = vec![1.0f64];
        for f in [
            vec![1.0, 3.0, 3.0, 1.0],
            vec![1.0, 0.0, 4.0],
            vec![1.0, 2000.0, 1e6],
        ] {
            let mut out = vec![0.0; poly.len() + f.len() - 1];
            for (i, a) in poly.iter().enumerate() {
                for (j, b) in f.iter().enumerate() {
                    out[i + j] += a * b;
                }
            }
            poly = out;
        }
        let n = poly.len() - 1;
        let mut m = DMatrix::zeros(n, n);
        for j in 0..n {
            m[(0, j)] = -poly[j + 1];
        }
        for i in 1..n {
            m[(i, i - 1)] = 1.0;
        }
        let mut ev = eigenvalues(&m).unwrap();
        ev.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        assert!((ev[0].re + 1000.0).abs() < 1e-3 && (ev[1].re + 1000.0).abs() < 1e-3);
        assert!(ev[2..5]
            .iter()
            .all(|e| (e - C64::new(-1.0, 0.0)).norm() < 1e-3));
        assert!(
            (ev[5] - C64::new(0.0, -2.0)).norm() < 1e-8
                && (ev[6] - C64::new(0.0, 2.0)).norm() < 1e-8
        );
        // exact zeros and a repeated block: the pattern that stalls nalgebra's Schur iteration
        let mut z = DMatrix::zeros(6, 6);
        z[(0, 1)] = 1.0;
        for i in 2..6 {
            z[(i, i)] = -1000.0;
        }
        z[(5, 1)] = -1000.0;
        let ev = eigenvalues(&z).unwrap();
        assert_eq!(ev.iter().filter(|e| e.norm() < 1e-9).count(), 2);
        assert_eq!(
            ev.iter().filter(|e| (e.re + 1000.0).abs() < 1e-9).count(),
            4
        );
    }

    #[test]
    fn bad_input_is_an_error() {
        let a = DMatrix::from_row_slice(2, 1, &[1.0, 2.0]);
        let e = StateSpace::new(
            a,
            DMatrix::zeros(2, 1),
            DMatrix::zeros(1, 2),
            DMatrix::zeros(1, 1),
        );
        assert!(matches!(e, Err(QuadError::InvalidInput(m)) if m.contains("A must be square")));
        let sys = ss(&[-1.0], &[1.0], &[1.0], 0.0);
        assert!(hinfnorm(&sys, None, 0.0).is_err());
        assert!(hinfnorm(&sys, Some(-1.0), 1e-8).is_err());
    }
}
