//! Second-order sections from zeros and poles: pairing, ordering and each section's realisation.
//!
//! Pairing (as scipy's `zpk2sos(pairing="nearest")`): pole groups (a complex pair, or two real poles taken in order
//! of closeness to the unit circle, one single real pole when their number is odd) are given the nearest zeros,
//! starting with the group closest to the unit circle. Unlike scipy's fixed-point ordering, the cascade runs with
//! that group FIRST: in floating point the round-off injected upstream of an integrator-like (z ~ 1) or resonant
//! section is what it amplifies (a biased rounding error integrated for 10 s), while its own input is then the
//! clean error signal; measured on the paper's controllers this is 10-500x more accurate in f32.
//!
//! Each section is a 1- or 2-state model x+ = x + (F x + g e), y = h x + d e in incremental ("delta") form, F = A - I:
//! a pole at z = 1 - 1e-6 (an s = -0.001 integrator at 1 kHz) is stored as the exact small number -1e-6 rather
//! than rounded to 1 in f32. Complex pairs sigma +- j omega use the coupled (Gold-Rader) form
//! A = [[sigma, omega], [-omega, sigma]], whose quantised poles sit on a uniform grid; real pairs a triangular
//! cascade A = [[p1, 1], [0, p2]] that stays valid for repeated poles.

use crate::error::{invalid, Result};
use crate::linalg::C64;

/// One section in f64, before casting to the run-time float type. `f` is A - I row-major.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Section {
    pub order: usize,
    pub f: [f64; 4],
    pub g: [f64; 2],
    pub h: [f64; 2],
    pub d: f64,
}

/// Splits roots into representatives of conjugate pairs (im > 0) and real roots; fails unless every complex root
/// has its conjugate (to a relative 1e-9).
fn split_conjugates(name: &str, roots: &[C64]) -> Result<(Vec<C64>, Vec<f64>)> {
    let mut pairs = Vec::new();
    let mut reals = Vec::new();
    let mut lower: Vec<C64> = roots.iter().copied().filter(|r| r.im < 0.0).collect();
    for r in roots {
        if !(r.re.is_finite() && r.im.is_finite()) {
            return invalid(format!("{name} has a non-finite root {r}"));
        }
        if r.im == 0.0 {
            reals.push(r.re);
        } else if r.im > 0.0 {
            let tol = 1e-9 * r.norm().max(1e-300);
            match lower.iter().position(|q| (q.conj() - r).norm() <= tol) {
                Some(i) => {
                    lower.swap_remove(i);
                    pairs.push(*r);
                }
                None => {
                    return invalid(format!("{name}: complex root {r} has no conjugate partner"))
                }
            }
        }
    }
    if !lower.is_empty() {
        return invalid(format!(
            "{name}: complex root {} has no conjugate partner",
            lower[0]
        ));
    }
    Ok((pairs, reals))
}

/// Distance of a root from the unit circle (the closer, the more lightly damped and sensitive).
fn circle_dist(p: C64) -> f64 {
    (p.norm() - 1.0).abs()
}

#[derive(Clone, Debug)]
enum PoleGroup {
    Complex(C64),
    Real2(f64, f64),
    Real1(f64),
}

impl PoleGroup {
    fn slots(&self) -> usize {
        match self {
            PoleGroup::Real1(_) => 1,
            _ => 2,
        }
    }
    fn rep(&self) -> C64 {
        match *self {
            PoleGroup::Complex(p) => p,
            PoleGroup::Real2(p, _) | PoleGroup::Real1(p) => C64::new(p, 0.0),
        }
    }
}

/// Zeros given to one section.
#[derive(Clone, Debug, Default)]
struct ZeroSet(Vec<C64>);

/// Pairs zeros with poles and orders the groups; returns (pole group, zeros) in cascade order.
fn pair(zeros: &[C64], poles: &[C64]) -> Result<Vec<(PoleGroup, ZeroSet)>> {
    if zeros.len() > poles.len() {
        return invalid(format!(
            "the controller is improper: {} zeros for {} poles",
            zeros.len(),
            poles.len()
        ));
    }
    let (pc, mut pr) = split_conjugates("poles", poles)?;
    let (mut zc, mut zr) = split_conjugates("zeros", zeros)?;
    pr.sort_by(|a, b| circle_dist(C64::new(*a, 0.0)).total_cmp(&circle_dist(C64::new(*b, 0.0))));
    let mut groups: Vec<PoleGroup> = pc.into_iter().map(PoleGroup::Complex).collect();
    for ch in pr.chunks(2) {
        groups.push(if ch.len() == 2 {
            PoleGroup::Real2(ch[0], ch[1])
        } else {
            PoleGroup::Real1(ch[0])
        });
    }
    groups.sort_by(|a, b| circle_dist(a.rep()).total_cmp(&circle_dist(b.rep())));

    let mut out = Vec::with_capacity(groups.len());
    for (gi, g) in groups.iter().enumerate() {
        let rest = &groups[gi + 1..];
        let g2 = rest.iter().filter(|x| x.slots() == 2).count();
        let g1 = rest.len() - g2;
        let feasible = |nc: usize, nr: usize| nc <= g2 && 2 * nc + nr <= 2 * g2 + g1;
        let rep = g.rep();
        let nearest_real = |zr: &Vec<f64>, skip: Option<usize>| -> Option<(usize, f64)> {
            zr.iter()
                .enumerate()
                .filter(|(i, _)| Some(*i) != skip)
                .map(|(i, z)| (i, (C64::new(*z, 0.0) - rep).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
        };
        let nearest_cplx = zc
            .iter()
            .enumerate()
            .map(|(i, z)| (i, (z - rep).norm().min((z.conj() - rep).norm())))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let r1 = nearest_real(&zr, None);
        let r2 = r1.and_then(|(i, _)| nearest_real(&zr, Some(i)));
        // Candidates as (distance, complex pairs used, real indices used).
        let mut cands: Vec<(f64, Option<usize>, Vec<usize>)> = Vec::new();
        if g.slots() == 2 {
            if let Some((i, dist)) = nearest_cplx {
                cands.push((dist, Some(i), vec![]));
            }
            if let (Some((i, d1)), Some((j, _))) = (r1, r2) {
                cands.push((d1, None, vec![i, j]));
            }
            cands.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        if let Some((i, d1)) = r1 {
            cands.push((d1, None, vec![i]));
        }
        cands.push((f64::INFINITY, None, vec![]));
        let chosen = cands.into_iter().find(|(_, c, rs)| {
            let nc = zc.len() - usize::from(c.is_some());
            let nr = zr.len() - rs.len();
            feasible(nc, nr)
        });
        let Some((_, c, mut rs)) = chosen else {
            return invalid("could not pair the zeros with the poles");
        };
        let mut set = Vec::new();
        if let Some(i) = c {
            let z = zc.swap_remove(i);
            set.push(z);
            set.push(z.conj());
        }
        rs.sort_unstable_by(|a, b| b.cmp(a));
        for i in rs {
            set.push(C64::new(zr.swap_remove(i), 0.0));
        }
        out.push((g.clone(), ZeroSet(set)));
    }
    if !zc.is_empty() || !zr.is_empty() {
        return invalid("could not pair every zero with a pole");
    }
    Ok(out)
}

/// Monic numerator coefficients (n0 z^2 + n1 z + n2) of up to two zeros, padded to degree 2.
fn numerator(z: &[C64]) -> [f64; 3] {
    match z.len() {
        0 => [0.0, 0.0, 1.0],
        1 => [0.0, 1.0, -z[0].re],
        _ => [1.0, -(z[0] + z[1]).re, (z[0] * z[1]).re],
    }
}

/// The realisation of one pole group with its zeros (monic numerator, gain applied elsewhere).
fn realise(g: &PoleGroup, z: &ZeroSet) -> Section {
    let z = &z.0;
    let nm = numerator(z);
    match *g {
        PoleGroup::Complex(p) => {
            let (sigma, omega) = (p.re, p.im);
            // Remainder N - n0 D = r1 z + r0 from root differences (accurate for near-cancelling roots).
            let (r1, r0) = if z.len() == 2 {
                let pc = p.conj();
                (
                    ((p - z[0]) + (pc - z[1])).re,
                    (z[0] * (z[1] - pc) + pc * (z[0] - p)).re,
                )
            } else {
                (nm[1], nm[2])
            };
            let c1 = r1;
            let c2 = -(r0 + r1 * sigma) / omega;
            Section {
                order: 2,
                f: [sigma - 1.0, omega, -omega, sigma - 1.0],
                g: [1.0, 0.0],
                h: [c1, c2],
                d: nm[0],
            }
        }
        PoleGroup::Real2(p1, p2) => {
            let (r1, r0) = if z.len() == 2 {
                let (a, b) = (C64::new(p1, 0.0), C64::new(p2, 0.0));
                (
                    ((a - z[0]) + (b - z[1])).re,
                    (z[0] * (z[1] - b) + b * (z[0] - a)).re,
                )
            } else {
                (nm[1], nm[2])
            };
            Section {
                order: 2,
                f: [p1 - 1.0, 1.0, 0.0, p2 - 1.0],
                g: [0.0, 1.0],
                h: [r0 + r1 * p1, r1],
                d: nm[0],
            }
        }
        PoleGroup::Real1(p) => {
            let (c, d) = if z.is_empty() {
                (1.0, 0.0)
            } else {
                (p - z[0].re, 1.0)
            };
            Section {
                order: 1,
                f: [p - 1.0, 0.0, 0.0, 0.0],
                g: [1.0, 0.0],
                h: [c, 0.0],
                d,
            }
        }
    }
}

/// Sections (cascade order) of k prod(z - z_i) / prod(z - p_j); the gain k is left to the caller.
pub fn sections_from_zpk(zeros: &[C64], poles: &[C64]) -> Result<Vec<Section>> {
    Ok(pair(zeros, poles)?
        .iter()
        .map(|(g, z)| realise(g, z))
        .collect())
}

/// Transfer function of a cascade at a complex point (for tests and checks).
pub fn eval_sections(secs: &[Section], gain: f64, z: C64) -> C64 {
    let mut h = C64::new(gain, 0.0);
    for s in secs {
        if s.order == 1 {
            let a = 1.0 + s.f[0];
            h *= C64::new(s.d, 0.0) + s.h[0] * s.g[0] / (z - a);
        } else {
            let a = [1.0 + s.f[0], s.f[1], s.f[2], 1.0 + s.f[3]];
            // (zI - A)^-1 g via the 2x2 inverse.
            let (m00, m01, m10, m11) = (
                z - a[0],
                C64::new(-a[1], 0.0),
                C64::new(-a[2], 0.0),
                z - a[3],
            );
            let det = m00 * m11 - m01 * m10;
            let x0 = (m11 * s.g[0] - m01 * s.g[1]) / det;
            let x1 = (-m10 * s.g[0] + m00 * s.g[1]) / det;
            h *= x0 * s.h[0] + x1 * s.h[1] + s.d;
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn direct(zeros: &[C64], poles: &[C64], z: C64) -> C64 {
        zeros.iter().map(|q| z - q).product::<C64>() / poles.iter().map(|p| z - p).product::<C64>()
    }

    #[test]
    fn cascade_reproduces_zpk() {
        let zeros = [
            C64::new(-1.0, 0.0),
            C64::new(0.62, 0.0),
            C64::new(0.995, 0.02),
            C64::new(0.995, -0.02),
            C64::new(0.9941, 0.0),
        ];
        let poles = [
            C64::new(-0.787, 0.0),
            C64::new(0.333, 0.0),
            C64::new(0.975, 0.0),
            C64::new(0.999999, 0.0),
            C64::new(0.96, 0.044),
            C64::new(0.96, -0.044),
        ];
        let secs = sections_from_zpk(&zeros, &poles).unwrap();
        assert_eq!(secs.iter().map(|s| s.order).sum::<usize>(), 6);
        for w in [0.01, 0.3, 1.0, 2.5] {
            let z = C64::from_polar(1.0, w);
            let a = eval_sections(&secs, 1.0, z);
            let b = direct(&zeros, &poles, z);
            assert!((a - b).norm() <= 1e-12 * b.norm(), "w={w}: {a} vs {b}");
        }
        // The pole closest to the unit circle is in the first section.
        assert!((secs[0].f[0] + 1e-6).abs() < 1e-15);
    }

    #[test]
    fn improper_and_unpaired_rejected() {
        let z = [C64::new(0.1, 0.0), C64::new(0.2, 0.0)];
        let p = [C64::new(0.5, 0.0)];
        assert!(sections_from_zpk(&z, &p).is_err());
        let p = [C64::new(0.5, 0.1), C64::new(0.2, 0.0)];
        assert!(sections_from_zpk(&[], &p).is_err());
    }
}
