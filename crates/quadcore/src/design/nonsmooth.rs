//! Nonsmooth minimisation: BFGS with the Lewis-Overton weak-Wolfe line search (the first phase of HANSO /
//! HIFOO), which converges on max-type functions such as an H-inf norm (nonsmooth where two peaks tie), and
//! box bounds by a smooth change of variables.
//!
//! The objective returns `f = +inf` where it is undefined (an unstable closed loop): the line search treats
//! that as a failed sufficient-decrease test and shortens the step, so iterates stay in the feasible set.

use crate::error::{invalid, Result};

/// Box bounds mapped onto unconstrained variables z: (lo, hi) by a logistic, (lo, inf) by lo + exp(z),
/// (-inf, hi) by hi - exp(z), free parameters unchanged. Gains that must be positive thus move on a log scale.
#[derive(Debug, Clone)]
pub struct Bounds {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

impl Bounds {
    /// Checks lower < upper for every parameter (NaN is refused; infinities are open ends).
    pub fn new(lower: Vec<f64>, upper: Vec<f64>, names: &[String]) -> Result<Self> {
        if lower.len() != upper.len() {
            return invalid("bounds: lower and upper must have one value per parameter");
        }
        for (i, (l, u)) in lower.iter().zip(&upper).enumerate() {
            let name = names
                .get(i)
                .map_or_else(|| format!("parameter {i}"), |s| s.clone());
            if l.is_nan() || u.is_nan() || *l == f64::INFINITY || *u == f64::NEG_INFINITY {
                return invalid(format!("bounds of {name}: ({l}, {u}) is not an interval"));
            }
            if l >= u {
                return invalid(format!(
                    "bounds of {name}: lower {l} must be below upper {u} (the bounds leave no value to tune)"
                ));
            }
        }
        Ok(Self { lower, upper })
    }

    pub fn len(&self) -> usize {
        self.lower.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lower.is_empty()
    }

    /// theta(z) and d theta / dz.
    pub fn to_theta(&self, z: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut th = Vec::with_capacity(z.len());
        let mut dj = Vec::with_capacity(z.len());
        for ((&zi, &l), &u) in z.iter().zip(&self.lower).zip(&self.upper) {
            let (t, d) = match (l.is_finite(), u.is_finite()) {
                (true, true) => {
                    let s = 1.0 / (1.0 + (-zi).exp());
                    (l + (u - l) * s, (u - l) * s * (1.0 - s))
                }
                (true, false) => {
                    let e = zi.exp();
                    (l + e, e)
                }
                (false, true) => {
                    let e = zi.exp();
                    (u - e, -e)
                }
                (false, false) => (zi, 1.0),
            };
            th.push(t);
            dj.push(d);
        }
        (th, dj)
    }

    /// z(theta); fails when theta is not strictly inside the bounds.
    pub fn to_z(&self, theta: &[f64], what: &str, names: &[String]) -> Result<Vec<f64>> {
        if theta.len() != self.len() {
            return invalid(format!(
                "{what} has {} values, the structure has {} parameters",
                theta.len(),
                self.len()
            ));
        }
        let mut z = Vec::with_capacity(theta.len());
        for (i, ((&t, &l), &u)) in theta.iter().zip(&self.lower).zip(&self.upper).enumerate() {
            if !(t > l && t < u) {
                let name = names
                    .get(i)
                    .map_or_else(|| format!("parameter {i}"), |s| s.clone());
                return invalid(format!(
                    "{what}: {name} = {t} is not strictly inside its bounds ({l}, {u})"
                ));
            }
            z.push(match (l.is_finite(), u.is_finite()) {
                (true, true) => ((t - l) / (u - t)).ln(),
                (true, false) => (t - l).ln(),
                (false, true) => (u - t).ln(),
                (false, false) => t,
            });
        }
        Ok(z)
    }
}

/// Stopping rules of [`bfgs`].
#[derive(Debug, Clone, Copy)]
pub struct BfgsOptions {
    pub max_iter: usize,
    /// Stop after `stall` consecutive iterations each decreasing f by less than `ftol * max(1, |f|)`.
    pub ftol: f64,
    pub stall: usize,
    /// Stop when the gradient norm falls below this.
    pub gtol: f64,
}

impl Default for BfgsOptions {
    fn default() -> Self {
        Self {
            max_iter: 200,
            ftol: 1e-9,
            stall: 4,
            gtol: 1e-10,
        }
    }
}

/// Outcome of [`bfgs`].
#[derive(Debug, Clone)]
pub struct BfgsResult {
    pub x: Vec<f64>,
    pub f: f64,
    pub iterations: usize,
    pub evaluations: usize,
    /// Why it stopped: "gradient", "stall", "line search", "iterations".
    pub reason: &'static str,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Weak Wolfe line search (Lewis & Overton 2013): bracketing by doubling, then bisection. Returns the step,
/// the new point, value and gradient, or None when no weak-Wolfe point was found in the budget.
#[allow(clippy::type_complexity)]
fn weak_wolfe<F>(
    obj: &mut F,
    x: &[f64],
    f0: f64,
    g0: &[f64],
    d: &[f64],
    evals: &mut usize,
) -> Result<Option<(f64, Vec<f64>, f64, Vec<f64>)>>
where
    F: FnMut(&[f64]) -> Result<(f64, Vec<f64>)>,
{
    let (c1, c2) = (1e-4, 0.5);
    let gd = dot(g0, d);
    let (mut lo, mut hi, mut t) = (0.0, f64::INFINITY, 1.0);
    let mut best: Option<(f64, Vec<f64>, f64, Vec<f64>)> = None;
    for _ in 0..60 {
        let xt: Vec<f64> = x.iter().zip(d).map(|(a, b)| a + t * b).collect();
        let (ft, gt) = obj(&xt)?;
        *evals += 1;
        if !(ft.is_finite() && ft <= f0 + c1 * t * gd) {
            hi = t;
        } else {
            if best.as_ref().is_none_or(|b| ft < b.2) {
                best = Some((t, xt.clone(), ft, gt.clone()));
            }
            if dot(&gt, d) < c2 * gd {
                lo = t;
            } else {
                return Ok(Some((t, xt, ft, gt)));
            }
        }
        t = if hi.is_finite() {
            0.5 * (lo + hi)
        } else if t < 1e6 {
            2.0 * lo.max(t)
        } else {
            break;
        };
        if hi.is_finite() && (hi - lo) < 1e-14 * (1.0 + lo) {
            break;
        }
    }
    // at a kink the curvature condition may be unattainable: accept the best sufficient-decrease point
    Ok(best)
}

/// Minimises `obj` (value and gradient; `+inf` outside the feasible set) from the feasible point `x0` by BFGS
/// with an inverse-Hessian update skipped when the curvature s'y is not positive.
pub fn bfgs<F>(mut obj: F, x0: &[f64], opts: &BfgsOptions) -> Result<BfgsResult>
where
    F: FnMut(&[f64]) -> Result<(f64, Vec<f64>)>,
{
    let n = x0.len();
    let mut x = x0.to_vec();
    let (mut f, mut g) = obj(&x)?;
    let mut evals = 1;
    if !f.is_finite() {
        return invalid("the starting point is infeasible (closed loop unstable)");
    }
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        h[i * n + i] = 1.0;
    }
    let mut stalled = 0;
    let mut first = true;
    for it in 0..opts.max_iter {
        let gn = dot(&g, &g).sqrt();
        if gn <= opts.gtol {
            return Ok(BfgsResult {
                x,
                f,
                iterations: it,
                evaluations: evals,
                reason: "gradient",
            });
        }
        let mut d: Vec<f64> = (0..n).map(|i| -dot(&h[i * n..(i + 1) * n], &g)).collect();
        if dot(&d, &g) >= 0.0 {
            // H lost positive definiteness numerically: restart from steepest descent
            for i in 0..n {
                for j in 0..n {
                    h[i * n + j] = if i == j { 1.0 } else { 0.0 };
                }
            }
            d = g.iter().map(|v| -v).collect();
        }
        if first {
            // first step of unit length in z (a factor e on a log-scaled gain)
            let dn = dot(&d, &d).sqrt();
            if dn > 1.0 {
                d.iter_mut().for_each(|v| *v /= dn);
            }
        }
        let Some((_, xn, fnew, gnew)) = weak_wolfe(&mut obj, &x, f, &g, &d, &mut evals)? else {
            return Ok(BfgsResult {
                x,
                f,
                iterations: it,
                evaluations: evals,
                reason: "line search",
            });
        };
        let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gnew.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        if sy > 1e-16 * dot(&s, &s).sqrt() * dot(&y, &y).sqrt() && sy > 0.0 {
            if first {
                // Nocedal-Wright scaling of the initial inverse Hessian
                let scale = sy / dot(&y, &y);
                h.iter_mut().for_each(|v| *v *= scale);
            }
            let hy: Vec<f64> = (0..n).map(|i| dot(&h[i * n..(i + 1) * n], &y)).collect();
            let yhy = dot(&y, &hy);
            let rho = 1.0 / sy;
            for i in 0..n {
                for j in 0..n {
                    h[i * n + j] +=
                        rho * ((1.0 + rho * yhy) * s[i] * s[j] - hy[i] * s[j] - s[i] * hy[j]);
                }
            }
        }
        first = false;
        let decrease = f - fnew;
        x = xn;
        g = gnew;
        let fold = f;
        f = fnew;
        if decrease <= opts.ftol * fold.abs().max(1.0) {
            stalled += 1;
            if stalled >= opts.stall {
                return Ok(BfgsResult {
                    x,
                    f,
                    iterations: it + 1,
                    evaluations: evals,
                    reason: "stall",
                });
            }
        } else {
            stalled = 0;
        }
    }
    Ok(BfgsResult {
        x,
        f,
        iterations: opts.max_iter,
        evaluations: evals,
        reason: "iterations",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bfgs_minimises_a_nonsmooth_max() {
        // f = max(|x0 - 1| + 2 x1^2, 0.5 (x0 + 1)^2 + |x1|): nonsmooth optimum where the pieces tie
        let obj = |x: &[f64]| -> Result<(f64, Vec<f64>)> {
            let a = (x[0] - 1.0).abs() + 2.0 * x[1] * x[1];
            let b = 0.5 * (x[0] + 1.0).powi(2) + x[1].abs();
            if a >= b {
                Ok((a, vec![(x[0] - 1.0).signum(), 4.0 * x[1]]))
            } else {
                Ok((b, vec![x[0] + 1.0, x[1].signum()]))
            }
        };
        let r = bfgs(obj, &[3.0, 2.0], &BfgsOptions::default()).unwrap();
        // on x1 = 0 the pieces are |x0 - 1| and 0.5 (x0 + 1)^2; they tie at x0 = sqrt(5) - 2
        let x0 = 5f64.sqrt() - 2.0;
        assert!((r.f - (1.0 - x0)).abs() < 1e-6, "{r:?}");
    }

    #[test]
    fn infeasible_points_shorten_the_step() {
        // minimum of (x - 2)^2 outside the feasible set x < 1: the iterate approaches the boundary
        let obj = |x: &[f64]| -> Result<(f64, Vec<f64>)> {
            if x[0] >= 1.0 {
                Ok((f64::INFINITY, vec![0.0]))
            } else {
                Ok(((x[0] - 2.0).powi(2), vec![2.0 * (x[0] - 2.0)]))
            }
        };
        let r = bfgs(obj, &[0.0], &BfgsOptions::default()).unwrap();
        assert!(r.x[0] < 1.0 && r.x[0] > 0.99, "{r:?}");
    }

    #[test]
    fn bounds_round_trip_and_reject_empty_intervals() {
        let names: Vec<String> = ["a", "b", "c", "d"].iter().map(|s| s.to_string()).collect();
        let b = Bounds::new(
            vec![0.0, -1.0, f64::NEG_INFINITY, f64::NEG_INFINITY],
            vec![f64::INFINITY, 2.0, 3.0, f64::INFINITY],
            &names,
        )
        .unwrap();
        let th = [0.5, 1.5, -4.0, 7.0];
        let z = b.to_z(&th, "x0", &names).unwrap();
        let (back, _) = b.to_theta(&z);
        for (x, y) in th.iter().zip(&back) {
            assert!((x - y).abs() < 1e-12);
        }
        assert!(b.to_z(&[0.0, 0.0, 0.0, 0.0], "x0", &names).is_err());
        assert!(Bounds::new(vec![1.0], vec![1.0], &names).is_err());
        assert!(Bounds::new(vec![2.0], vec![1.0], &names).is_err());
    }
}
