//! The one frequency-response evaluator: `G(x) = C (x I - A)^-1 B + D` of one model at many points `x`, in
//! O(n^2) per point instead of the O(n^3) of a dense solve. A is reduced to upper-Hessenberg form once,
//! `A = Q H Q'`, so `G(x) = (C Q) (x I - H)^-1 (Q' B) + D`, and each point is one Gaussian elimination of the
//! Hessenberg `x I - H` (one subdiagonal entry per column).
//!
//! Whether to balance first is the caller's choice of realisation ([`StateSpace::balanced`]): it recovers the
//! digits an H-inf controller's mix of 1e-3 and 1e7 entries costs at low frequency, but it loses digits on
//! others (the paper's stacked weighted loop near DC: a relative error of 1.4e-6 unbalanced, 4e-6 balanced).

use nalgebra::DMatrix;

use super::StateSpace;
use crate::linalg::C64;

/// A pivot of `x I - H` at or below this fraction of its largest entry means `x` is a pole to working
/// precision.
const POLE_TOLERANCE: f64 = 1e-14;

/// [`StateSpace`] prepared for frequency responses (built once per model, shared by every point).
#[derive(Clone, Debug)]
pub struct FrequencyEvaluator {
    n: usize,
    m: usize,
    p: usize,
    /// H row-major n x n (upper Hessenberg: entries below the subdiagonal are never read).
    h: Vec<f64>,
    /// The largest |H_ij| off the diagonal (the off-diagonal part of the scale of `x I - H`).
    h_offdiag: f64,
    /// Q' B column-major n x m (column j is input j).
    b: Vec<f64>,
    /// C Q row-major p x n.
    c: Vec<f64>,
    /// D row-major p x m.
    d: Vec<f64>,
}

impl FrequencyEvaluator {
    /// Reduces the A of `sys` to Hessenberg form.
    pub fn new(sys: &StateSpace) -> Self {
        let (n, m, p) = (sys.order(), sys.inputs(), sys.outputs());
        let d = sys.d().transpose().as_slice().to_vec();
        if n == 0 {
            return Self {
                n,
                m,
                p,
                h: Vec::new(),
                h_offdiag: 0.0,
                b: Vec::new(),
                c: Vec::new(),
                d,
            };
        }
        let (q, h) = sys.a().clone().hessenberg().unpack();
        let h = h.transpose().as_slice().to_vec();
        let mut h_offdiag = 0.0f64;
        for i in 0..n {
            for j in i.saturating_sub(1)..n {
                if j != i {
                    h_offdiag = h_offdiag.max(h[i * n + j].abs());
                }
            }
        }
        Self {
            n,
            m,
            p,
            h,
            h_offdiag,
            b: (q.transpose() * sys.b()).as_slice().to_vec(),
            c: (sys.c() * &q).transpose().as_slice().to_vec(),
            d,
        }
    }

    /// X = (x I - H)^-1 (Q' B), column-major n x m; `None` when `x` is a pole to working precision.
    fn solve(&self, x: C64) -> Option<Vec<C64>> {
        let n = self.n;
        if n == 0 {
            return Some(Vec::new());
        }
        let zero = C64::new(0.0, 0.0);
        // x I - H row-major, from the subdiagonal on (the entries left of it stay zero and are never read)
        let mut a: Vec<C64> = Vec::with_capacity(n * n);
        let mut scale = self.h_offdiag;
        for i in 0..n {
            let lo = i.saturating_sub(1);
            a.extend(std::iter::repeat_n(zero, lo));
            a.extend(
                self.h[i * n + lo..(i + 1) * n]
                    .iter()
                    .map(|&v| C64::new(-v, 0.0)),
            );
            let diag = &mut a[i * n + i];
            *diag += x;
            scale = scale.max(diag.norm());
        }
        let mut r: Vec<C64> = self.b.iter().map(|&v| C64::new(v, 0.0)).collect();
        let tiny = POLE_TOLERANCE * scale.max(f64::MIN_POSITIVE);
        // Gaussian elimination with partial pivoting: only row k+1 has an entry below the diagonal in column k
        for k in 0..n {
            let (top, bottom) = a.split_at_mut((k + 1) * n);
            let row = &mut top[k * n + k..];
            let mut piv = row[0].norm();
            if k + 1 < n {
                let next = &mut bottom[k..n];
                let below = next[0].norm();
                if below > piv {
                    row.swap_with_slice(next);
                    for col in r.chunks_exact_mut(n) {
                        col.swap(k, k + 1);
                    }
                    piv = below;
                }
                if piv <= tiny {
                    return None;
                }
                let f = next[0] / row[0];
                if f != zero {
                    for (t, v) in next.iter_mut().zip(row.iter()) {
                        *t -= f * v;
                    }
                    for col in r.chunks_exact_mut(n) {
                        let rk = col[k];
                        col[k + 1] -= f * rk;
                    }
                }
            } else if piv <= tiny {
                return None;
            }
        }
        for col in r.chunks_exact_mut(n) {
            for k in (0..n).rev() {
                let row = &a[k * n + k + 1..(k + 1) * n];
                let mut acc = col[k];
                for (v, xv) in row.iter().zip(&col[k + 1..]) {
                    acc -= v * xv;
                }
                col[k] = acc / a[k * n + k];
            }
        }
        Some(r)
    }

    /// Output `i`, input `j` of G from the solution X of [`FrequencyEvaluator::solve`].
    fn entry(&self, xs: &[C64], i: usize, j: usize) -> C64 {
        let n = self.n;
        let y: C64 = xs[j * n..(j + 1) * n]
            .iter()
            .zip(&self.c[i * n..(i + 1) * n])
            .map(|(&xk, &ck)| xk * ck)
            .sum();
        y + self.d[i * self.m + j]
    }

    /// G at the complex point `x` (s or z), p x m; `None` when `x` is a pole to working precision.
    pub fn eval(&self, x: C64) -> Option<DMatrix<C64>> {
        let xs = self.solve(x)?;
        Some(DMatrix::from_fn(self.p, self.m, |i, j| {
            self.entry(&xs, i, j)
        }))
    }

    /// G[0, 0] at `x` (the response of a SISO model) without building a matrix; `None` at a pole.
    pub fn eval_siso(&self, x: C64) -> Option<C64> {
        if self.m == 1 {
            let xs = self.solve(x)?;
            return Some(self.entry(&xs, 0, 0));
        }
        self.eval(x).map(|g| g[(0, 0)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::TimeBase;

    #[test]
    fn matches_the_dense_solve_for_a_badly_scaled_mimo_model() {
        // a 4-state, 2-input, 3-output model under the similarity diag(1e-4, 1, 1e4, 1e2)
        let a0 = [
            -1.0, 2.0, 0.0, 0.5, -3.0, -0.2, 1.0, 0.0, 0.0, 0.4, -5.0, 2.0, 1.0, 0.0, -1.0, -0.7,
        ];
        let t = [1e-4, 1.0, 1e4, 1e2];
        let a = DMatrix::from_fn(4, 4, |i, j| a0[i * 4 + j] * t[j] / t[i]);
        let b = DMatrix::from_fn(4, 2, |i, j| (1.0 + i as f64 - j as f64) / t[i]);
        let c = DMatrix::from_fn(3, 4, |i, j| ((i * 4 + j) as f64 * 0.37).sin() * t[j]);
        let d = DMatrix::from_fn(3, 2, |i, j| 0.1 * (i + 2 * j) as f64);
        let sys = StateSpace::new(a, b, c, d, TimeBase::Continuous).unwrap();
        let ev = FrequencyEvaluator::new(&sys.balanced().unwrap());
        for w in [1e-3, 0.1, 1.0, 7.0, 1e3] {
            let x = C64::new(0.0, w);
            let (got, want) = (ev.eval(x).unwrap(), sys.eval(x).unwrap());
            assert_eq!(got.shape(), (3, 2));
            let err = (&got - &want).iter().map(|v| v.norm()).fold(0.0, f64::max);
            let size = want.iter().map(|v| v.norm()).fold(0.0, f64::max);
            assert!(err <= 1e-9 * size, "w = {w}: {got} vs {want}");
            assert_eq!(ev.eval_siso(x), Some(got[(0, 0)]));
        }
        // a pole is reported, not divided by
        let int = StateSpace::siso("G", &[0.0], &[1.0], &[1.0], 0.5, TimeBase::Continuous).unwrap();
        let ev = FrequencyEvaluator::new(&int);
        assert!(ev.eval_siso(C64::new(0.0, 0.0)).is_none());
        assert_eq!(ev.eval_siso(C64::new(0.0, 2.0)), Some(C64::new(0.5, -0.5)));
        let gain = FrequencyEvaluator::new(&StateSpace::gain(3.0, TimeBase::Continuous).unwrap());
        assert_eq!(gain.eval_siso(C64::new(0.0, 1.0)), Some(C64::new(3.0, 0.0)));
    }
}
