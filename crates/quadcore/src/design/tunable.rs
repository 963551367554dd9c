//! Tunable controller blocks: a state-space model whose matrix entries are expressions of named parameters.
//!
//! An expression is a node of a [`Tape`] (constants, parameters, + - * /, negation, exp, tan, sqrt), built
//! on the Python side by operator overloading and sent as four arrays. Evaluation is forward-mode: every node
//! carries its value and its gradient with respect to all parameters, so a [`TunableSs`] returns its
//! matrices and their exact partial derivatives (the structures are tiny: a few parameters, a few nodes).
//! Polynomial entries (continuous PID with a tunable filter, cascades of gains) and rational ones
//! (Tustin/backward-Euler discretisations at a fixed rate) are both covered.

use nalgebra::DMatrix;

use crate::error::{invalid, Result};
use crate::lti::{StateSpace, TimeBase};

/// One tape node; operands refer to earlier nodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Op {
    Const(f64),
    Param(usize),
    Add(usize, usize),
    Sub(usize, usize),
    Mul(usize, usize),
    Div(usize, usize),
    Neg(usize),
    Exp(usize),
    Tan(usize),
    Sqrt(usize),
}

/// Operation codes of the binding's array encoding (`code, a, b, value` per node).
pub const CODES: [&str; 10] = [
    "const", "param", "add", "sub", "mul", "div", "neg", "exp", "tan", "sqrt",
];

/// A topologically ordered expression graph over `n_params` parameters.
#[derive(Debug, Clone)]
pub struct Tape {
    ops: Vec<Op>,
    n_params: usize,
}

impl Tape {
    /// Checks that every operand refers to an earlier node and every parameter index is in range.
    pub fn new(ops: Vec<Op>, n_params: usize) -> Result<Self> {
        for (i, op) in ops.iter().enumerate() {
            let args: &[usize] = match op {
                Op::Const(v) => {
                    if !v.is_finite() {
                        return invalid(format!("tape node {i}: constant {v} is not finite"));
                    }
                    &[]
                }
                Op::Param(p) => {
                    if *p >= n_params {
                        return invalid(format!(
                            "tape node {i}: parameter index {p} out of range ({n_params} parameters)"
                        ));
                    }
                    &[]
                }
                Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) => &[*a, *b],
                Op::Neg(a) | Op::Exp(a) | Op::Tan(a) | Op::Sqrt(a) => &[*a],
            };
            if let Some(a) = args.iter().find(|&&a| a >= i) {
                return invalid(format!(
                    "tape node {i} refers to node {a}, which is not an earlier node"
                ));
            }
        }
        Ok(Self { ops, n_params })
    }

    /// Decodes the binding's arrays (`code[i]` an index into [`CODES`], operands `a[i]`, `b[i]`, constant
    /// `value[i]`).
    pub fn from_arrays(
        code: &[i64],
        a: &[i64],
        b: &[i64],
        value: &[f64],
        n_params: usize,
    ) -> Result<Self> {
        let n = code.len();
        if a.len() != n || b.len() != n || value.len() != n {
            return invalid("tape arrays code, a, b and value must have equal lengths");
        }
        let idx = |v: i64, i: usize| -> Result<usize> {
            usize::try_from(v).map_err(|_| {
                crate::QuadError::InvalidInput(format!("tape node {i}: negative operand {v}"))
            })
        };
        let mut ops = Vec::with_capacity(n);
        for i in 0..n {
            let op = match code[i] {
                0 => Op::Const(value[i]),
                1 => Op::Param(idx(a[i], i)?),
                2 => Op::Add(idx(a[i], i)?, idx(b[i], i)?),
                3 => Op::Sub(idx(a[i], i)?, idx(b[i], i)?),
                4 => Op::Mul(idx(a[i], i)?, idx(b[i], i)?),
                5 => Op::Div(idx(a[i], i)?, idx(b[i], i)?),
                6 => Op::Neg(idx(a[i], i)?),
                7 => Op::Exp(idx(a[i], i)?),
                8 => Op::Tan(idx(a[i], i)?),
                9 => Op::Sqrt(idx(a[i], i)?),
                c => return invalid(format!("tape node {i}: unknown operation code {c}")),
            };
            ops.push(op);
        }
        Self::new(ops, n_params)
    }

    pub fn len(&self) -> usize {
        self.ops.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ops.is_empty()
    }

    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// Values (`val[node]`) and gradients (`grad[node * n_params + p]`) of every node at `theta`.
    /// Fails when a division by zero, a pole of tan or a negative square root produces a non-finite value.
    pub fn eval(&self, theta: &[f64], val: &mut Vec<f64>, grad: &mut Vec<f64>) -> Result<()> {
        let np = self.n_params;
        val.clear();
        val.resize(self.ops.len(), 0.0);
        grad.clear();
        grad.resize(self.ops.len() * np, 0.0);
        for (i, op) in self.ops.iter().enumerate() {
            let (head, tail) = grad.split_at_mut(i * np);
            let g = &mut tail[..np];
            let ga = |a: usize| &head[a * np..(a + 1) * np];
            let v = match *op {
                Op::Const(c) => c,
                Op::Param(p) => {
                    g[p] = 1.0;
                    theta[p]
                }
                Op::Add(a, b) => {
                    for ((gi, x), y) in g.iter_mut().zip(ga(a)).zip(ga(b)) {
                        *gi = x + y;
                    }
                    val[a] + val[b]
                }
                Op::Sub(a, b) => {
                    for ((gi, x), y) in g.iter_mut().zip(ga(a)).zip(ga(b)) {
                        *gi = x - y;
                    }
                    val[a] - val[b]
                }
                Op::Mul(a, b) => {
                    let (va, vb) = (val[a], val[b]);
                    for ((gi, x), y) in g.iter_mut().zip(ga(a)).zip(ga(b)) {
                        *gi = x * vb + va * y;
                    }
                    va * vb
                }
                Op::Div(a, b) => {
                    let (va, vb) = (val[a], val[b]);
                    let q = va / vb;
                    for ((gi, x), y) in g.iter_mut().zip(ga(a)).zip(ga(b)) {
                        *gi = (x - q * y) / vb;
                    }
                    q
                }
                Op::Neg(a) => {
                    for (gi, x) in g.iter_mut().zip(ga(a)) {
                        *gi = -x;
                    }
                    -val[a]
                }
                Op::Exp(a) => {
                    let e = val[a].exp();
                    for (gi, x) in g.iter_mut().zip(ga(a)) {
                        *gi = e * x;
                    }
                    e
                }
                Op::Tan(a) => {
                    let t = val[a].tan();
                    for (gi, x) in g.iter_mut().zip(ga(a)) {
                        *gi = (1.0 + t * t) * x;
                    }
                    t
                }
                Op::Sqrt(a) => {
                    let r = val[a].sqrt();
                    for (gi, x) in g.iter_mut().zip(ga(a)) {
                        *gi = 0.5 * x / r;
                    }
                    r
                }
            };
            if !v.is_finite() || g.iter().any(|x| !x.is_finite()) {
                return invalid(format!(
                    "the tunable block's expression node {i} is not finite at the parameters {theta:?}"
                ));
            }
            val[i] = v;
        }
        Ok(())
    }
}

/// A tunable state-space block x' = A(theta) x + B(theta) y, u = C(theta) x + D(theta) y: each entry is a tape
/// node (`None` is a structural zero). `ny` inputs (the measurements), `nu` outputs (the plant inputs).
#[derive(Debug, Clone)]
pub struct TunableSs {
    pub tape: Tape,
    pub nk: usize,
    pub ny: usize,
    pub nu: usize,
    /// Row-major entries of A (nk x nk), B (nk x ny), C (nu x nk), D (nu x ny).
    pub entries: [Vec<Option<usize>>; 4],
}

/// The block at one parameter point (the state-space model, on the plants' time base) and the partial
/// derivatives of its matrices (one matrix per parameter).
#[derive(Debug, Clone)]
pub struct BlockValue {
    pub sys: StateSpace,
    pub da: Vec<DMatrix<f64>>,
    pub db: Vec<DMatrix<f64>>,
    pub dc: Vec<DMatrix<f64>>,
    pub dd: Vec<DMatrix<f64>>,
}

impl TunableSs {
    pub fn new(
        tape: Tape,
        nk: usize,
        ny: usize,
        nu: usize,
        entries: [Vec<Option<usize>>; 4],
    ) -> Result<Self> {
        let shapes = [(nk, nk), (nk, ny), (nu, nk), (nu, ny)];
        for (k, ((r, c), e)) in shapes.iter().zip(entries.iter()).enumerate() {
            let name = ["A", "B", "C", "D"][k];
            if e.len() != r * c {
                return invalid(format!(
                    "tunable block: {name} needs {} entries ({r}x{c}), got {}",
                    r * c,
                    e.len()
                ));
            }
            if let Some(i) = e.iter().flatten().find(|&&i| i >= tape.len()) {
                return invalid(format!(
                    "tunable block: {name} refers to tape node {i}, the tape has {} nodes",
                    tape.len()
                ));
            }
        }
        if ny == 0 || nu == 0 {
            return invalid("tunable block: needs at least one input and one output");
        }
        Ok(Self {
            tape,
            nk,
            ny,
            nu,
            entries,
        })
    }

    pub fn n_params(&self) -> usize {
        self.tape.n_params()
    }

    /// The block on time base `time` and its matrices' parameter derivatives at `theta`. A parameter point
    /// where an entry is not finite is an `InvalidInput` error (the tape's check; `StateSpace::new` checks
    /// again), which the structured objective reads as infeasible (+inf).
    pub fn eval(&self, theta: &[f64], time: TimeBase) -> Result<BlockValue> {
        let np = self.n_params();
        if theta.len() != np {
            return invalid(format!(
                "theta has {} values, the block has {np} parameters",
                theta.len()
            ));
        }
        let (mut val, mut grad) = (Vec::new(), Vec::new());
        self.tape.eval(theta, &mut val, &mut grad)?;
        let shapes = [
            (self.nk, self.nk),
            (self.nk, self.ny),
            (self.nu, self.nk),
            (self.nu, self.ny),
        ];
        let mut mats = Vec::with_capacity(4);
        let mut ders = Vec::with_capacity(4);
        for ((r, c), e) in shapes.iter().zip(self.entries.iter()) {
            let m = DMatrix::from_fn(*r, *c, |i, j| e[i * c + j].map_or(0.0, |n| val[n]));
            let d: Vec<DMatrix<f64>> = (0..np)
                .map(|p| {
                    DMatrix::from_fn(*r, *c, |i, j| {
                        e[i * c + j].map_or(0.0, |n| grad[n * np + p])
                    })
                })
                .collect();
            mats.push(m);
            ders.push(d);
        }
        let mut mi = mats.into_iter();
        let mut di = ders.into_iter();
        let mut m = || mi.next().unwrap_or_default();
        Ok(BlockValue {
            sys: StateSpace::new(m(), m(), m(), m(), time)?,
            da: di.next().unwrap_or_default(),
            db: di.next().unwrap_or_default(),
            dc: di.next().unwrap_or_default(),
            dd: di.next().unwrap_or_default(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_gradients_match_finite_differences() {
        // f = exp(p0) * p1 / (p0 + tan(p1)) - sqrt(p1)
        let ops = vec![
            Op::Param(0),
            Op::Param(1),
            Op::Exp(0),
            Op::Mul(2, 1),
            Op::Tan(1),
            Op::Add(0, 4),
            Op::Div(3, 5),
            Op::Sqrt(1),
            Op::Sub(6, 7),
        ];
        let tape = Tape::new(ops, 2).unwrap();
        let th = [0.3, 0.7];
        let (mut v, mut g) = (Vec::new(), Vec::new());
        tape.eval(&th, &mut v, &mut g).unwrap();
        let last = tape.len() - 1;
        for p in 0..2 {
            let h = 1e-6;
            let mut tp = th;
            tp[p] += h;
            let mut tm = th;
            tm[p] -= h;
            let (mut vp, mut vm, mut gg) = (Vec::new(), Vec::new(), Vec::new());
            tape.eval(&tp, &mut vp, &mut gg).unwrap();
            tape.eval(&tm, &mut vm, &mut gg).unwrap();
            let fd = (vp[last] - vm[last]) / (2.0 * h);
            assert!(
                (fd - g[last * 2 + p]).abs() < 1e-7,
                "{fd} vs {}",
                g[last * 2 + p]
            );
        }
    }

    #[test]
    fn bad_tapes_are_rejected() {
        assert!(Tape::new(vec![Op::Add(0, 1)], 0).is_err());
        assert!(Tape::new(vec![Op::Param(3)], 2).is_err());
        let t = Tape::new(vec![Op::Param(0), Op::Const(0.0), Op::Div(0, 1)], 1).unwrap();
        let (mut v, mut g) = (Vec::new(), Vec::new());
        assert!(t.eval(&[1.0], &mut v, &mut g).is_err());
        assert!(Tape::from_arrays(&[42], &[0], &[0], &[0.0], 0).is_err());
    }
}
