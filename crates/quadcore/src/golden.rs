//! The one golden-section search of the core: the bracketed one-dimensional search that the H-inf norm's peak
//! polish, the fixed-structure tuner's peak refinement and mu's D-scaling each run.

/// 1 / phi, the fraction of the bracket each step keeps.
const INV_PHI: f64 = 0.618_033_988_749_894_9;

/// Golden-section search of `f` on `[lo, hi]`: at most `steps` steps, stopping before a step once
/// `done(a, b)` holds for the current bracket `[a, b]`. `left(f1, f2)` says, from the values at the lower and
/// upper interior points, whether the optimum lies left of the upper one (`f1 > f2` maximises, `f1 <= f2`
/// minimises; its treatment of ties decides which side a plateau keeps). Returns `(x, f(x))` of the interior
/// point `left` prefers at the end. `f` is called in bracket order: lower, then upper interior point first.
pub fn golden_section<E>(
    mut f: impl FnMut(f64) -> Result<f64, E>,
    lo: f64,
    hi: f64,
    steps: usize,
    done: impl Fn(f64, f64) -> bool,
    left: impl Fn(f64, f64) -> bool,
) -> Result<(f64, f64), E> {
    let (mut a, mut b) = (lo, hi);
    let mut x1 = b - INV_PHI * (b - a);
    let mut x2 = a + INV_PHI * (b - a);
    let mut f1 = f(x1)?;
    let mut f2 = f(x2)?;
    for _ in 0..steps {
        if done(a, b) {
            break;
        }
        if left(f1, f2) {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - INV_PHI * (b - a);
            f1 = f(x1)?;
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + INV_PHI * (b - a);
            f2 = f(x2)?;
        }
    }
    Ok(if left(f1, f2) { (x1, f1) } else { (x2, f2) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::convert::Infallible;

    #[test]
    fn finds_the_maximum_and_the_minimum_and_passes_errors_on() {
        let f = |x: f64| Ok::<f64, Infallible>(-(x - 0.3) * (x - 0.3));
        let never = |_: f64, _: f64| false;
        let Ok((x, v)) = golden_section(f, -2.0, 3.0, 80, never, |f1, f2| f1 > f2);
        assert!((x - 0.3).abs() < 1e-7 && v <= 0.0, "{x} {v}");
        let g = |x: f64| Ok::<f64, Infallible>((x.ln() - 1.0).powi(2));
        let small = |a: f64, b: f64| b - a <= 1e-9;
        let Ok((x, _)) = golden_section(g, 0.5, 10.0, 200, small, |f1, f2| f1 <= f2);
        assert!((x - 1f64.exp()).abs() < 1e-6, "{x}");
        let mut calls = 0;
        let h = |x: f64| {
            calls += 1;
            if calls > 3 {
                Err(format!("stopped at {x}"))
            } else {
                Ok(x)
            }
        };
        assert!(golden_section(h, 0.0, 1.0, 10, never, |f1, f2| f1 > f2).is_err());
        assert_eq!(calls, 4);
    }
}
