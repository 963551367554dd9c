//! Mixed real/complex structured singular value (mu) bounds of a frequency stack of square complex matrices.
//!
//! The uncertainty `Delta = diag(Delta_1, ..., Delta_m)` is made of blocks of three kinds:
//! - [`BlockKind::Real`] of size k: a repeated real scalar `delta I_k`, `delta` in `[-1, 1]`;
//! - [`BlockKind::RepeatedComplex`] of size k: a repeated complex scalar `delta I_k`, `|delta| <= 1`;
//! - [`BlockKind::Full`] of size k: a full complex `k x k` block of norm <= 1.
//!
//! `mu(M) = 1 / min { sigma_max(Delta) : det(I - M Delta) = 0 }`.
//!
//! - Upper bound ([`super::ssv_upper`]): the D-G scaling bound of Fan, Tits & Doyle (1991) in the form of Young,
//!   Newlin & Doyle: `mu <= beta` if `M^H D M + j (G M - M^H G) - beta^2 D <= 0` for a `D > 0` commuting with
//!   `Delta` and a Hermitian `G` nonzero on the real blocks only. It is minimised by BFGS on a smoothed largest
//!   eigenvalue; every evaluated point is a valid bound, so the reported one is the best found.
//! - Lower bound ([`super::ssv_lower`]): the mixed power iteration of Young & Doyle gives a candidate structured
//!   `Delta`; it is certified by finding the exact `Delta / beta` that makes `I - M Delta / beta` singular, so
//!   the lower bound always comes with its destabilising perturbation.

use super::ssv_lower::lower_bound;
use super::ssv_upper::UpperProblem;
use crate::error::{check_finite, invalid, Result};
use nalgebra::DMatrix;
use rayon::prelude::*;

pub use crate::linalg::C64;

/// The kind of one uncertainty block (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockKind {
    Real,
    RepeatedComplex,
    Full,
}

/// One block of the structure: its kind and its size `k` (the block is `k x k`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Block {
    pub kind: BlockKind,
    pub size: usize,
}

/// A validated block structure with the row offsets of its blocks.
#[derive(Clone, Debug)]
pub struct Structure {
    pub(crate) blocks: Vec<Block>,
    pub(crate) offsets: Vec<usize>,
    pub(crate) n: usize,
}

impl Structure {
    /// Checks that there is at least one block and every size is >= 1.
    pub fn new(blocks: &[Block]) -> Result<Self> {
        if blocks.is_empty() {
            return invalid("blocks must hold at least one block");
        }
        let mut offsets = Vec::with_capacity(blocks.len());
        let mut n = 0;
        for (i, b) in blocks.iter().enumerate() {
            if b.size == 0 {
                return invalid(format!("blocks[{i}] has size 0; sizes must be >= 1"));
            }
            offsets.push(n);
            n += b.size;
        }
        Ok(Structure {
            blocks: blocks.to_vec(),
            offsets,
            n,
        })
    }

    /// The matrix size the structure fits (sum of the block sizes).
    pub fn dim(&self) -> usize {
        self.n
    }

    /// `(offset, block)` pairs.
    pub(crate) fn iter(&self) -> impl Iterator<Item = (usize, Block)> + '_ {
        self.offsets
            .iter()
            .copied()
            .zip(self.blocks.iter().copied())
    }
}

/// Bounds at one frequency.
#[derive(Clone, Debug)]
pub struct SsvPoint {
    /// D-G scaled upper bound of mu.
    pub upper: f64,
    /// Certified lower bound of mu (0 when no destabilising perturbation was found).
    pub lower: f64,
    /// A structured perturbation with `sigma_max = 1 / lower` and `det(I - M Delta) = 0` (zero when `lower` = 0).
    pub delta: DMatrix<C64>,
    /// The scaling `D` of the upper bound (positive definite, commuting with the structure).
    pub d: DMatrix<C64>,
    /// The scaling `G` of the upper bound (Hermitian, nonzero on the real blocks only).
    pub g: DMatrix<C64>,
}

/// Upper and lower bounds of mu for one matrix, starting the upper-bound search from `warm` (scaling parameters
/// of a neighbouring frequency) when given. Returns the point and the parameters found.
fn ssv_one(m: &DMatrix<C64>, s: &Structure, warm: Option<&[f64]>) -> (SsvPoint, Vec<f64>) {
    let n = s.n;
    // mu is homogeneous of degree one: work on M / sigma_max(M), so tolerances are relative.
    let scale = m.clone().svd(false, false).singular_values.max();
    if scale == 0.0 || !scale.is_finite() {
        let z = DMatrix::zeros(n, n);
        let point = SsvPoint {
            upper: 0.0,
            lower: 0.0,
            delta: z.clone(),
            d: DMatrix::identity(n, n),
            g: z,
        };
        return (point, UpperProblem::identity_params(s));
    }
    let mn = m.map(|v| v / scale);
    let (lb, delta) = lower_bound(&mn, s);
    let prob = UpperProblem::new(&mn, s);
    let (ub2, x) = prob.minimise(warm, lb * lb);
    let upper = ub2.max(0.0).sqrt().max(lb);
    let (d, g) = prob.scalings(&x);
    let point = SsvPoint {
        upper: upper * scale,
        lower: lb * scale,
        delta: delta / C64::new(scale, 0.0),
        d,
        g: g * C64::new(scale, 0.0),
    };
    (point, x)
}

/// Frequencies handled in sequence by one task: each warm-starts the next, neighbours on a grid having nearby
/// optimal scalings.
const CHUNK: usize = 16;

/// mu bounds for each matrix of `ms` (all `n x n`, `n` = the structure's size), in parallel over chunks of
/// neighbouring frequencies.
pub fn ssv(ms: &[DMatrix<C64>], s: &Structure) -> Result<Vec<SsvPoint>> {
    for (i, m) in ms.iter().enumerate() {
        if m.nrows() != s.n || m.ncols() != s.n {
            return invalid(format!(
                "M[{i}] is {}x{} but the blocks add up to {}x{}",
                m.nrows(),
                m.ncols(),
                s.n,
                s.n
            ));
        }
        let flat: Vec<f64> = m.iter().flat_map(|v| [v.re, v.im]).collect();
        check_finite(&format!("M[{i}]"), &flat)?;
    }
    let out: Vec<Vec<SsvPoint>> = ms
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut warm: Option<Vec<f64>> = None;
            chunk
                .iter()
                .map(|m| {
                    let (p, x) = ssv_one(m, s, warm.as_deref());
                    warm = Some(x);
                    p
                })
                .collect()
        })
        .collect();
    Ok(out.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::Rng;

    fn c(re: f64, im: f64) -> C64 {
        C64::new(re, im)
    }

    fn blocks(spec: &[(BlockKind, usize)]) -> Structure {
        let b: Vec<Block> = spec
            .iter()
            .map(|&(kind, size)| Block { kind, size })
            .collect();
        Structure::new(&b).unwrap()
    }

    fn one(m: DMatrix<C64>, s: &Structure) -> SsvPoint {
        ssv(&[m], s).unwrap().pop().unwrap()
    }

    fn random_matrix(rng: &mut Rng, n: usize) -> DMatrix<C64> {
        DMatrix::from_fn(n, n, |_, _| c(rng.normal(), rng.normal()))
    }

    /// A random n x n matrix from `seed`, one block of `kind` over it, and its bounds.
    fn random_one_block(
        seed: u64,
        kind: BlockKind,
        n: usize,
    ) -> (DMatrix<C64>, Structure, SsvPoint) {
        let s = blocks(&[(kind, n)]);
        let m = random_matrix(&mut Rng::new(seed), n);
        let p = one(m.clone(), &s);
        check_delta(&m, &s, &p);
        (m, s, p)
    }

    fn sigma_max(m: &DMatrix<C64>) -> f64 {
        m.clone().svd(false, false).singular_values.max()
    }

    /// The perturbation must be structured, of norm 1/lower, and make I - M Delta singular.
    fn check_delta(m: &DMatrix<C64>, s: &Structure, p: &SsvPoint) {
        if p.lower == 0.0 {
            return;
        }
        let n = s.n;
        assert!((sigma_max(&p.delta) * p.lower - 1.0).abs() < 1e-8);
        let i_md = DMatrix::<C64>::identity(n, n) - m * &p.delta;
        let smin = i_md.svd(false, false).singular_values.min();
        assert!(smin < 1e-7, "I - M Delta not singular: {smin}");
        let block_of = |i: usize| s.iter().position(|(o, b)| (o..o + b.size).contains(&i));
        for i in 0..n {
            for j in 0..n {
                if block_of(i) != block_of(j) {
                    assert!(p.delta[(i, j)].norm() < 1e-12, "Delta not block diagonal");
                }
            }
        }
        for (o, b) in s.iter() {
            let blk = p.delta.view((o, o), (b.size, b.size));
            if b.kind == BlockKind::Full {
                continue;
            }
            // a repeated scalar (real for a real block) times the identity
            let d0 = blk[(0, 0)];
            if b.kind == BlockKind::Real {
                assert!(d0.im.abs() < 1e-10 * (1.0 + d0.norm()));
            }
            for i in 0..b.size {
                for j in 0..b.size {
                    let want = if i == j { d0 } else { c(0.0, 0.0) };
                    assert!((blk[(i, j)] - want).norm() < 1e-10);
                }
            }
        }
    }

    #[test]
    fn real_scalar_on_real_and_complex_numbers() {
        let s = blocks(&[(BlockKind::Real, 1)]);
        let p = one(DMatrix::from_element(1, 1, c(-0.7, 0.0)), &s);
        assert!((p.upper - 0.7).abs() < 1e-10 && (p.lower - 0.7).abs() < 1e-10);
        check_delta(&DMatrix::from_element(1, 1, c(-0.7, 0.0)), &s, &p);
        // No real delta makes 1 - m delta vanish for a non-real m: mu = 0.
        let p = one(DMatrix::from_element(1, 1, c(0.3, 0.4)), &s);
        assert!(p.upper < 1e-6, "upper {}", p.upper);
        assert_eq!(p.lower, 0.0);
    }

    #[test]
    fn diagonal_real_matrix_mu_is_largest_entry() {
        let s = blocks(&[
            (BlockKind::Real, 1),
            (BlockKind::Real, 1),
            (BlockKind::Real, 1),
        ]);
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            c(0.5, 0.0),
            c(-2.0, 0.0),
            c(1.5, 0.0),
        ]));
        let p = one(m.clone(), &s);
        assert!((p.upper - 2.0).abs() < 1e-8, "upper {}", p.upper);
        assert!((p.lower - 2.0).abs() < 1e-8, "lower {}", p.lower);
        check_delta(&m, &s, &p);
    }

    #[test]
    fn full_block_is_sigma_max() {
        let (m, _, p) = random_one_block(3, BlockKind::Full, 4);
        let sm = sigma_max(&m);
        assert!((p.upper - sm).abs() < 1e-10 * sm);
        assert!((p.lower - sm).abs() < 1e-8 * sm, "{} vs {sm}", p.lower);
    }

    #[test]
    fn repeated_complex_scalar_is_spectral_radius_bounded() {
        // One repeated complex scalar on the whole matrix: mu = spectral radius.
        let (m, _, p) = random_one_block(5, BlockKind::RepeatedComplex, 3);
        let rho = m
            .clone()
            .schur()
            .eigenvalues()
            .unwrap()
            .iter()
            .map(|v| v.norm())
            .fold(0.0, f64::max);
        assert!((p.lower - rho).abs() < 1e-8 * rho, "{} vs {rho}", p.lower);
        assert!(p.upper >= p.lower && p.upper <= sigma_max(&m) * (1.0 + 1e-12));
    }

    #[test]
    fn random_mixed_bounds_are_ordered_and_close() {
        let mut rng = Rng::new(11);
        let s = blocks(&[
            (BlockKind::Real, 1),
            (BlockKind::Full, 1),
            (BlockKind::Full, 2),
        ]);
        let ms: Vec<DMatrix<C64>> = (0..40).map(|_| random_matrix(&mut rng, 4)).collect();
        let pts = ssv(&ms, &s).unwrap();
        let mut worst = 0.0f64;
        for (m, p) in ms.iter().zip(&pts) {
            assert!(
                p.lower <= p.upper * (1.0 + 1e-9),
                "{} > {}",
                p.lower,
                p.upper
            );
            assert!(p.upper <= sigma_max(m) * (1.0 + 1e-12));
            check_delta(m, &s, p);
            worst = worst.max(1.0 - p.lower / p.upper);
        }
        assert!(worst < 0.1, "gap {worst}");
    }

    #[test]
    fn bad_shapes_are_errors() {
        assert!(Structure::new(&[]).is_err());
        assert!(Structure::new(&[Block {
            kind: BlockKind::Full,
            size: 0
        }])
        .is_err());
        let s = blocks(&[(BlockKind::Full, 2)]);
        let e = ssv(&[DMatrix::zeros(3, 3)], &s).unwrap_err();
        assert!(format!("{e}").contains("M[0] is 3x3"), "{e}");
        let mut m = DMatrix::zeros(2, 2);
        m[(0, 1)] = c(f64::NAN, 0.0);
        assert!(ssv(&[m], &s).is_err());
    }
}
