//! Random stable perturbations Delta with ||Delta||inf <= 1 for the multiplicative uncertainty G0 (1 + W Delta).
//!
//! Each run draws, from its own sub-stream of the seed, one of three shapes with equal probability, all stable
//! with peak gain |g| <= 1 over frequency:
//! - a static gain `g`,
//! - a first-order all-pass `g (a - s) / (a + s)` (|Delta(jw)| = |g| at every frequency: phase-only uncertainty),
//! - a first-order low-pass `g a / (s + a)` (|Delta| falls off above the corner),
//!
//! with `g` uniform in [-1, 1] and the corner `a` log-uniform in [corner_min, corner_max] rad/s.

use crate::error::{invalid, Result};
use crate::sim::rng::Rng;

/// Shape of one Delta draw.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeltaKind {
    Static = 0,
    AllPass = 1,
    LowPass = 2,
}

/// One perturbation: Delta(s) as a (at most first-order) state-space `x' = -a x + u`, `y = c x + d u`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Delta {
    pub kind: DeltaKind,
    pub gain: f64,
    pub corner: f64,
}

impl Delta {
    pub const ZERO: Delta = Delta {
        kind: DeltaKind::Static,
        gain: 0.0,
        corner: 0.0,
    };

    /// State-space (a, b, c, d) of Delta; `None` for the state when static.
    pub fn ss(&self) -> (Option<(f64, f64, f64)>, f64) {
        let (g, a) = (self.gain, self.corner);
        match self.kind {
            DeltaKind::Static => (None, g),
            // (a - s)/(a + s) = -1 + 2a/(s + a)
            DeltaKind::AllPass => (Some((-a, 1.0, 2.0 * a * g)), -g),
            DeltaKind::LowPass => (Some((-a, 1.0, a * g)), 0.0),
        }
    }
}

/// The sampling law of Delta.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeltaSampler {
    pub corner_min: f64,
    pub corner_max: f64,
}

impl Default for DeltaSampler {
    fn default() -> Self {
        Self {
            corner_min: 1.0,
            corner_max: 1000.0,
        }
    }
}

impl DeltaSampler {
    pub fn new(corner_min: f64, corner_max: f64) -> Result<Self> {
        if !(corner_min.is_finite()
            && corner_max.is_finite()
            && corner_min > 0.0
            && corner_max >= corner_min)
        {
            return invalid(format!(
                "corner range must satisfy 0 < corner_min <= corner_max < inf (rad/s), got [{corner_min}, {corner_max}]"
            ));
        }
        Ok(Self {
            corner_min,
            corner_max,
        })
    }

    /// One draw (consumes exactly three uniforms so later draws of the run are aligned whatever the shape).
    pub fn draw(&self, rng: &mut Rng) -> Delta {
        let k = rng.uniform();
        let gain = rng.uniform_range(-1.0, 1.0);
        let (l0, l1) = (self.corner_min.ln(), self.corner_max.ln());
        let corner = (l0 + (l1 - l0) * rng.uniform()).exp();
        let kind = if k < 1.0 / 3.0 {
            DeltaKind::Static
        } else if k < 2.0 / 3.0 {
            DeltaKind::AllPass
        } else {
            DeltaKind::LowPass
        };
        Delta { kind, gain, corner }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_bounded_and_reproducible() {
        let s = DeltaSampler::default();
        let mut seen = [0usize; 3];
        for i in 0..3000 {
            let d = s.draw(&mut Rng::substream(7, i));
            assert_eq!(d, s.draw(&mut Rng::substream(7, i)));
            assert!(d.gain.abs() <= 1.0 && (1.0..=1000.0).contains(&d.corner));
            seen[d.kind as usize] += 1;
            // Peak gain of the shape is |g| (all-pass: everywhere, low-pass: at DC).
            let (x, dd) = d.ss();
            let dc = match x {
                Some((a, b, c)) => dd - c * b / a,
                None => dd,
            };
            assert!(dc.abs() <= 1.0 + 1e-12);
        }
        assert!(seen.iter().all(|&c| c > 900));
        assert!(DeltaSampler::new(0.0, 1.0).is_err());
        assert!(DeltaSampler::new(10.0, 1.0).is_err());
    }
}
