//! The one state-space model of the core: `x' = A x + B u` (continuous) or `x[k+1] = A x[k] + B u[k]` (discrete,
//! sample time `dt`), `y = C x + D u`, built by one validated constructor that checks shapes, finiteness and the
//! time base. Every module takes this type; specialised kernels (Monte-Carlo lanes, fixed-size simulation, the
//! SOS realisation) are built from it, and [`FrequencyEvaluator`] evaluates its frequency response at many
//! points.

use nalgebra::DMatrix;

use crate::error::{invalid, QuadError, Result};
use crate::linalg::{self, C64};

mod frequency;
pub use frequency::FrequencyEvaluator;

/// Continuous time (`s = j w`) or discrete time with sample time `dt` in s (`z = exp(j w dt)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeBase {
    Continuous,
    Discrete(f64),
}

impl TimeBase {
    /// `None` is continuous time; `Some(dt)` must be a positive finite sample time (s).
    pub fn new(dt: Option<f64>) -> Result<Self> {
        match dt {
            None => Ok(TimeBase::Continuous),
            Some(dt) if dt.is_finite() && dt > 0.0 => Ok(TimeBase::Discrete(dt)),
            Some(dt) => invalid(format!("dt must be positive and finite, got {dt}")),
        }
    }

    /// The sample time (s), `None` for continuous time.
    pub fn dt(self) -> Option<f64> {
        match self {
            TimeBase::Continuous => None,
            TimeBase::Discrete(dt) => Some(dt),
        }
    }

    /// The point of the stability boundary at frequency `omega` (rad/s): `j omega` or `exp(j omega dt)`.
    pub fn point(self, omega: f64) -> C64 {
        match self {
            TimeBase::Continuous => C64::new(0.0, omega),
            TimeBase::Discrete(dt) => C64::from_polar(1.0, omega * dt),
        }
    }
}

/// A real state-space model with its time base; the fields are private so every instance went through
/// [`StateSpace::new`].
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    time: TimeBase,
}

impl StateSpace {
    /// The one constructor: A n x n, B n x m, C p x n, D p x m with m, p >= 1, all entries finite.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
        time: TimeBase,
    ) -> Result<Self> {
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
            // column-major storage: entry k is row k % rows, column k / rows
            if let Some(k) = m.iter().position(|v| !v.is_finite()) {
                return invalid(format!(
                    "{name} has a non-finite entry at ({}, {})",
                    k % m.nrows(),
                    k / m.nrows()
                ));
            }
        }
        TimeBase::new(time.dt())?;
        Ok(Self { a, b, c, d, time })
    }

    /// A SISO model from row-major A (n*n entries), B and C (n entries each) and D; error messages start with
    /// `name` (the argument the model came from).
    pub fn siso(
        name: &str,
        a: &[f64],
        b: &[f64],
        c: &[f64],
        d: f64,
        time: TimeBase,
    ) -> Result<Self> {
        let n = b.len();
        let named = |msg: String| QuadError::InvalidInput(format!("{name}: {msg}"));
        if a.len() != n * n {
            return Err(named(format!(
                "A must have n*n = {} entries for n = {n} states (len(B)), got {}",
                n * n,
                a.len()
            )));
        }
        if c.len() != n {
            return Err(named(format!(
                "C must have {n} entries (len(B)), got {}",
                c.len()
            )));
        }
        Self::new(
            DMatrix::from_row_slice(n, n, a),
            DMatrix::from_column_slice(n, 1, b),
            DMatrix::from_row_slice(1, n, c),
            DMatrix::from_element(1, 1, d),
            time,
        )
        .map_err(|e| match e {
            QuadError::InvalidInput(m) => named(m),
            other => other,
        })
    }

    /// A static SISO gain `d`.
    pub fn gain(d: f64, time: TimeBase) -> Result<Self> {
        Self::siso("gain", &[], &[], &[], d, time)
    }

    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }

    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }

    pub fn c(&self) -> &DMatrix<f64> {
        &self.c
    }

    pub fn d(&self) -> &DMatrix<f64> {
        &self.d
    }

    pub fn time(&self) -> TimeBase {
        self.time
    }

    /// Sample time (s), `None` for a continuous model.
    pub fn dt(&self) -> Option<f64> {
        self.time.dt()
    }

    /// Number of states.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }

    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }

    pub fn is_siso(&self) -> bool {
        self.inputs() == 1 && self.outputs() == 1
    }

    /// Fails with a message naming `name` unless the model has one input and one output.
    pub fn require_siso(&self, name: &str) -> Result<()> {
        if self.is_siso() {
            Ok(())
        } else {
            invalid(format!(
                "{name} must be SISO, got {} outputs x {} inputs",
                self.outputs(),
                self.inputs()
            ))
        }
    }

    /// The feed-through D[0, 0] (the D of a SISO model).
    pub fn feedthrough(&self) -> f64 {
        self.d[(0, 0)]
    }

    /// A in row-major order (n*n entries), the layout of the fixed-size kernels.
    pub fn a_row_major(&self) -> Vec<f64> {
        self.a.transpose().as_slice().to_vec()
    }

    /// The first column of B (the B of a SISO model).
    pub fn b_column(&self) -> Vec<f64> {
        self.b.column(0).iter().copied().collect()
    }

    /// The first row of C (the C of a SISO model).
    pub fn c_row(&self) -> Vec<f64> {
        self.c.row(0).iter().copied().collect()
    }

    /// The same transfer function in the state `x = D x'` that balances A (`linalg::balance`, powers of two, so
    /// exact): `(D^-1 A D, D^-1 B, C D, D)`.
    pub fn balanced(&self) -> Result<StateSpace> {
        let mut a = self.a.clone();
        let scale = linalg::balance(&mut a);
        let mut b = self.b.clone();
        let mut c = self.c.clone();
        for (i, f) in scale.iter().enumerate() {
            b.row_mut(i).unscale_mut(*f);
            c.column_mut(i).scale_mut(*f);
        }
        StateSpace::new(a, b, c, self.d.clone(), self.time)
    }

    /// Eigenvalues of A.
    pub fn poles(&self) -> Result<Vec<C64>> {
        linalg::eigenvalues(&self.a)
    }

    /// G = C (x I - A)^-1 B + D at a complex point x (s or z).
    pub fn eval(&self, x: C64) -> Result<DMatrix<C64>> {
        let n = self.order();
        let mut g = linalg::complex(&self.d);
        if n == 0 {
            return Ok(g);
        }
        let sol = linalg::shifted(x, &self.a)
            .lu()
            .solve(&linalg::complex(&self.b))
            .ok_or_else(|| QuadError::Numerical(format!("x I - A is singular at x = {x}")))?;
        g += linalg::complex(&self.c) * sol;
        Ok(g)
    }

    /// G[0, 0] at a real point x (None when x is a pole to working precision).
    pub fn eval_real(&self, x: f64) -> Option<f64> {
        let n = self.order();
        let d = self.feedthrough();
        if n == 0 {
            return Some(d);
        }
        let m = DMatrix::<f64>::identity(n, n) * x - &self.a;
        let sol = m.lu().solve(&self.b.columns(0, 1).into_owned())?;
        let g = d + (self.c.rows(0, 1) * sol)[(0, 0)];
        g.is_finite().then_some(g)
    }

    /// Exact zero-order-hold discretisation of a continuous model over `dt` (s).
    pub fn zoh(&self, dt: f64) -> Result<StateSpace> {
        if self.time != TimeBase::Continuous {
            return invalid("zoh needs a continuous model");
        }
        let time = TimeBase::new(Some(dt)).map_err(|_| {
            QuadError::InvalidInput(format!(
                "dt must be a positive finite sample time in s, got {dt}"
            ))
        })?;
        let (phi, gamma) = zoh_matrices(&self.a, &self.b, dt)?;
        StateSpace::new(phi, gamma, self.c.clone(), self.d.clone(), time)
    }
}

/// (Phi, Gamma) = (e^{A dt}, int_0^dt e^{A t} dt B), from the exponential of the augmented matrix
/// [[A, B], [0, 0]] dt.
pub fn zoh_matrices(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    dt: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let (n, m) = (a.nrows(), b.ncols());
    let mut big = DMatrix::<f64>::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    let e = linalg::expm(&big)?;
    Ok((
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    ))
}

/// Exact ZOH discretisation of a SISO x' = A x + B u over `dt` with row-major slices: returns row-major Phi and
/// Gamma, the layout of the Monte-Carlo lanes.
pub fn zoh(a: &[f64], b: &[f64], dt: f64) -> Result<(Vec<f64>, Vec<f64>)> {
    let n = b.len();
    let sys = StateSpace::siso("plant", a, b, &vec![0.0; n], 0.0, TimeBase::Continuous)?;
    let d = sys.zoh(dt)?;
    Ok((d.a_row_major(), d.b_column()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructor_checks_shapes_finiteness_and_time_base() {
        let e = StateSpace::new(
            DMatrix::from_row_slice(2, 1, &[1.0, 2.0]),
            DMatrix::zeros(2, 1),
            DMatrix::zeros(1, 2),
            DMatrix::zeros(1, 1),
            TimeBase::Continuous,
        );
        assert!(matches!(e, Err(QuadError::InvalidInput(m)) if m.contains("A must be square")));
        let e = StateSpace::siso("G", &[f64::NAN], &[1.0], &[1.0], 0.0, TimeBase::Continuous);
        assert!(
            matches!(e, Err(QuadError::InvalidInput(m)) if m.starts_with("G: A has a non-finite"))
        );
        let e = StateSpace::siso("K", &[1.0, 0.0], &[1.0], &[1.0], 0.0, TimeBase::Continuous);
        assert!(matches!(e, Err(QuadError::InvalidInput(m)) if m.contains("n*n")));
        let e = StateSpace::siso("K", &[0.5], &[1.0], &[1.0], 0.0, TimeBase::Discrete(-1.0));
        assert!(matches!(e, Err(QuadError::InvalidInput(m)) if m.contains("dt must be positive")));
        let g = StateSpace::gain(2.0, TimeBase::Continuous).unwrap();
        assert_eq!((g.order(), g.feedthrough(), g.is_siso()), (0, 2.0, true));
    }

    #[test]
    fn evaluation_and_row_major_layout() {
        // 2 (s - 0.3) / (s^2 - 1.3 s + 0.4) in controllable form
        let sys = StateSpace::siso(
            "G",
            &[1.3, -0.4, 1.0, 0.0],
            &[1.0, 0.0],
            &[2.0, -0.6],
            0.0,
            TimeBase::Discrete(0.01),
        )
        .unwrap();
        assert_eq!(sys.a_row_major(), vec![1.3, -0.4, 1.0, 0.0]);
        assert_eq!(
            (sys.b_column(), sys.c_row()),
            (vec![1.0, 0.0], vec![2.0, -0.6])
        );
        let x = 2.0;
        let exact = 2.0 * (x - 0.3) / (x * x - 1.3 * x + 0.4);
        assert!((sys.eval_real(x).unwrap() - exact).abs() < 1e-14);
        assert!((sys.eval(C64::new(x, 0.0)).unwrap()[(0, 0)].re - exact).abs() < 1e-14);
        assert!(sys.eval_real(0.5).is_none() || sys.eval_real(0.5).unwrap().abs() > 1e12);
    }

    #[test]
    fn zoh_first_order() {
        // x' = -a x + a u: Phi = e^{-a dt}, Gamma = 1 - e^{-a dt}.
        let (a, dt) = (5.373, 1e-3);
        let (phi, gam) = zoh(&[-a], &[a], dt).unwrap();
        assert!((phi[0] - (-a * dt).exp()).abs() < 1e-15);
        assert!((gam[0] - (1.0 - (-a * dt).exp())).abs() < 1e-15);
        assert!(zoh(&[1.0, 2.0], &[1.0], dt).is_err());
        assert!(zoh(&[1.0], &[1.0], 0.0).is_err());
        let sys = StateSpace::siso("G", &[-a], &[a], &[1.0], 0.0, TimeBase::Discrete(dt)).unwrap();
        assert!(sys.zoh(dt).is_err());
    }
}
