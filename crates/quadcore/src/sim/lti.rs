//! Linear time-invariant SISO plants: exact zero-order-hold discretisation (matrix exponential) and a stepper.

use crate::error::{check_finite, invalid, QuadError, Result};
use nalgebra::DMatrix;

/// Matrix exponential by scaling and squaring with the degree-13 Pade approximant (Higham 2005): accurate to a
/// few ulps of the norm for the small, possibly stiff matrices of a plant over one sample.
pub fn expm(a: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    if a.ncols() != n {
        return invalid("expm needs a square matrix");
    }
    if n == 0 {
        return Ok(a.clone());
    }
    const B: [f64; 14] = [
        64764752532480000.0,
        32382376266240000.0,
        7771770303897600.0,
        1187353796428800.0,
        129060195264000.0,
        10559470521600.0,
        670442572800.0,
        33522128640.0,
        1323241920.0,
        40840800.0,
        960960.0,
        16380.0,
        182.0,
        1.0,
    ];
    const THETA13: f64 = 5.371920351148152;
    let norm1 = (0..n)
        .map(|j| a.column(j).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    if !norm1.is_finite() {
        return Err(QuadError::Numerical("expm: non-finite matrix".into()));
    }
    let s = if norm1 > THETA13 {
        (norm1 / THETA13).log2().ceil() as i32
    } else {
        0
    };
    let a = a * 2f64.powi(-s);
    let eye = DMatrix::<f64>::identity(n, n);
    let a2 = &a * &a;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let u_inner = &a6 * (&a6 * B[13] + &a4 * B[11] + &a2 * B[9])
        + &a6 * B[7]
        + &a4 * B[5]
        + &a2 * B[3]
        + &eye * B[1];
    let u = &a * u_inner;
    let v = &a6 * (&a6 * B[12] + &a4 * B[10] + &a2 * B[8])
        + &a6 * B[6]
        + &a4 * B[4]
        + &a2 * B[2]
        + &eye * B[0];
    let mut r = (&v - &u)
        .lu()
        .solve(&(&v + &u))
        .ok_or_else(|| QuadError::Numerical("expm: singular Pade denominator".into()))?;
    for _ in 0..s {
        r = &r * &r;
    }
    Ok(r)
}

/// Exact ZOH discretisation of x' = A x + B u over `dt`: returns (Phi, Gamma) = (e^{A dt}, int_0^dt e^{A t} dt B),
/// from the exponential of the augmented matrix [[A, B], [0, 0]] dt. `a` is row-major n x n, `b` has n entries.
pub fn zoh(a: &[f64], b: &[f64], dt: f64) -> Result<(Vec<f64>, Vec<f64>)> {
    let n = b.len();
    if a.len() != n * n {
        return invalid(format!(
            "a must have n*n = {} entries for n = {n} states, got {}",
            n * n,
            a.len()
        ));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return invalid(format!(
            "dt must be a positive finite sample time in s, got {dt}"
        ));
    }
    check_finite("a", a)?;
    check_finite("b", b)?;
    let mut m = DMatrix::<f64>::zeros(n + 1, n + 1);
    for i in 0..n {
        for j in 0..n {
            m[(i, j)] = a[i * n + j] * dt;
        }
        m[(i, n)] = b[i] * dt;
    }
    let e = expm(&m)?;
    let mut phi = vec![0.0; n * n];
    let mut gam = vec![0.0; n];
    for i in 0..n {
        for j in 0..n {
            phi[i * n + j] = e[(i, j)];
        }
        gam[i] = e[(i, n)];
    }
    Ok((phi, gam))
}

/// A discrete SISO plant x+ = A x + B u, y = C x + D u (A row-major), stepped once per sample.
#[derive(Clone, Debug)]
pub struct DiscreteLti {
    n: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: f64,
    dt: f64,
    x: Vec<f64>,
    tmp: Vec<f64>,
}

impl DiscreteLti {
    /// From discrete matrices sampled every `dt` s.
    pub fn new(a: &[f64], b: &[f64], c: &[f64], d: f64, dt: f64) -> Result<Self> {
        let n = b.len();
        if a.len() != n * n {
            return invalid(format!(
                "a must have n*n = {} entries for n = {n} states, got {}",
                n * n,
                a.len()
            ));
        }
        if c.len() != n {
            return invalid(format!("c must have {n} entries, got {}", c.len()));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return invalid(format!(
                "dt must be a positive finite sample time in s, got {dt}"
            ));
        }
        check_finite("a", a)?;
        check_finite("b", b)?;
        check_finite("c", c)?;
        if !d.is_finite() {
            return invalid(format!("d must be finite, got {d}"));
        }
        Ok(Self {
            n,
            a: a.to_vec(),
            b: b.to_vec(),
            c: c.to_vec(),
            d,
            dt,
            x: vec![0.0; n],
            tmp: vec![0.0; n],
        })
    }

    /// Exact ZOH discretisation of the continuous plant x' = A x + B u, y = C x + D u.
    pub fn from_continuous(a: &[f64], b: &[f64], c: &[f64], d: f64, dt: f64) -> Result<Self> {
        let (phi, gam) = zoh(a, b, dt)?;
        Self::new(&phi, &gam, c, d, dt)
    }

    /// Output for input `u` at the current sample, then advances the state.
    #[inline]
    pub fn step(&mut self, u: f64) -> f64 {
        let n = self.n;
        let y = self.output(u);
        for i in 0..n {
            let row = &self.a[i * n..(i + 1) * n];
            self.tmp[i] = row.iter().zip(&self.x).map(|(a, x)| a * x).sum::<f64>() + self.b[i] * u;
        }
        std::mem::swap(&mut self.x, &mut self.tmp);
        y
    }

    /// Output C x + D u without advancing.
    #[inline]
    pub fn output(&self, u: f64) -> f64 {
        self.c.iter().zip(&self.x).map(|(c, x)| c * x).sum::<f64>() + self.d * u
    }

    pub fn reset(&mut self) {
        self.x.iter_mut().for_each(|v| *v = 0.0);
    }

    pub fn state(&self) -> Vec<f64> {
        self.x.clone()
    }

    pub fn set_state(&mut self, x: &[f64]) -> Result<()> {
        if x.len() != self.n {
            return invalid(format!(
                "state must have {} entries, got {}",
                self.n,
                x.len()
            ));
        }
        check_finite("state", x)?;
        self.x.copy_from_slice(x);
        Ok(())
    }

    pub fn order(&self) -> usize {
        self.n
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The matrices (A row-major, B, C, D).
    pub fn matrices(&self) -> (&[f64], &[f64], &[f64], f64) {
        (&self.a, &self.b, &self.c, self.d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expm_of_rotation_and_stiff_diagonal() {
        let w = 3.0;
        let m = DMatrix::from_row_slice(2, 2, &[0.0, w, -w, 0.0]);
        let e = expm(&m).unwrap();
        assert!((e[(0, 0)] - w.cos()).abs() < 1e-14 && (e[(0, 1)] - w.sin()).abs() < 1e-14);
        let m = DMatrix::from_row_slice(2, 2, &[-24.77, 0.0, 0.0, -1e-6]);
        let e = expm(&m).unwrap();
        assert!((e[(0, 0)] / (-24.77f64).exp() - 1.0).abs() < 1e-12);
        let err = (e[(1, 1)] - (-1e-6f64).exp()).abs();
        assert!(
            err < 1e-15,
            "{err:e} {:e}",
            e[(0, 0)] / (-24.77f64).exp() - 1.0
        );
    }

    #[test]
    fn zoh_first_order() {
        // x' = -a x + a u: Phi = e^{-a dt}, Gamma = 1 - e^{-a dt}.
        let (a, dt) = (5.373, 1e-3);
        let (phi, gam) = zoh(&[-a], &[a], dt).unwrap();
        assert!((phi[0] - (-a * dt).exp()).abs() < 1e-15);
        assert!((gam[0] - (1.0 - (-a * dt).exp())).abs() < 1e-15);
        let mut p = DiscreteLti::from_continuous(&[-a], &[a], &[1.0], 0.0, dt).unwrap();
        let mut y = 0.0;
        for _ in 0..1000 {
            y = p.step(1.0);
        }
        // After 1000 steps of dt the state is 1 - e^{-a t} at t = 0.999 s (output lags one sample).
        assert!((y - (1.0 - (-a * 0.999f64).exp())).abs() < 1e-12);
        assert!(zoh(&[1.0, 2.0], &[1.0], dt).is_err());
        assert!(DiscreteLti::new(&[1.0], &[1.0], &[1.0], f64::NAN, dt).is_err());
    }
}
