//! One error type for the whole core; the binding maps it to Python `ValueError`.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum QuadError {
    /// An argument is out of its domain; the message names it.
    #[error("{0}")]
    InvalidInput(String),
    /// A numerical procedure did not converge or broke down.
    #[error("{0}")]
    Numerical(String),
    /// The user asked to stop (Ctrl-C) during a long run.
    #[error("interrupted")]
    Interrupted,
}

pub type Result<T> = std::result::Result<T, QuadError>;

/// Shorthand for an `InvalidInput` error.
pub fn invalid<T>(msg: impl Into<String>) -> Result<T> {
    Err(QuadError::InvalidInput(msg.into()))
}

/// Fails with a message naming `name` unless every value is finite.
pub fn check_finite(name: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => invalid(format!("{name} has a non-finite value at index {i}")),
        None => Ok(()),
    }
}

/// Fails unless the input and output of a record (named `names`) are finite and of one length: the check every
/// input/output record gets before identification or simulation.
pub fn check_record(names: (&str, &str), input: &[f64], output: &[f64]) -> Result<()> {
    check_finite(names.0, input)?;
    check_finite(names.1, output)?;
    if input.len() != output.len() {
        return invalid(format!(
            "{} and {} lengths differ ({} vs {})",
            names.0,
            names.1,
            input.len(),
            output.len()
        ));
    }
    Ok(())
}

/// Fails unless `delay` (s) is finite and non-negative.
pub fn check_delay(delay: f64) -> Result<()> {
    if delay.is_finite() && delay >= 0.0 {
        Ok(())
    } else {
        invalid(format!(
            "delay must be non-negative and finite, got {delay}"
        ))
    }
}

/// An empty vector with room for `n` elements, or an `InvalidInput` error naming `what` when that memory cannot
/// be had (`Vec::with_capacity` would abort the process or panic with "capacity overflow" instead).
pub fn try_with_capacity<T>(what: &str, n: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        let bytes = (n as f64) * (std::mem::size_of::<T>() as f64);
        QuadError::InvalidInput(format!(
            "{what} needs {bytes:.4e} bytes ({n} elements), which cannot be allocated"
        ))
    })?;
    Ok(v)
}

/// `vec![value; n]` that reports an allocation failure as an `InvalidInput` error naming `what`.
pub fn try_filled<T: Clone>(what: &str, n: usize, value: T) -> Result<Vec<T>> {
    let mut v = try_with_capacity(what, n)?;
    v.resize(n, value);
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_allocations_are_errors_not_aborts() {
        for n in [usize::MAX, 1 << 62, 1 << 50] {
            match try_with_capacity::<f64>("the thing", n) {
                Err(QuadError::InvalidInput(m)) => assert!(m.contains("the thing"), "{m}"),
                other => panic!("expected an allocation error, got {other:?}"),
            }
        }
        assert_eq!(try_filled("small", 3, 1.5).unwrap(), vec![1.5; 3]);
    }
}
