//! What a controller's policy observes (issue 18, docs/model.md "Age-aware observations"): the
//! state it has and, optionally, how old that state is and how uncertain.
//!
//! The input of a policy is the state used (the fresh estimate x_tilde on a reception, else the
//! predictor's x_hat), followed by
//! - the age feature ln(beta), beta the AoI of eq. (3) after the slot's reception (0 when fresh),
//! - the covariance feature ln(1 + tr Sigma), Sigma the covariance of the state used: the MMSE
//!   covariance V of eq. (10) on a reception, the predictor's Psi otherwise, 0 in warm-up.
//!
//! Logarithms keep both features O(1) over the ages (1 to ~30) and covariances (1e-3 to 1e3) of
//! the paper's setting, which the tanh layers of a small MLP need.

use crate::error::Result;

named_kinds! {
    /// What a policy takes after the state.
    #[derive(Default)]
    pub enum PolicyInput ("observation") {
        /// The state alone (every policy of the paper).
        #[default]
        State = "state",
        /// The state and ln(beta).
        StateAge = "state+age",
        /// The state, ln(beta) and ln(1 + tr Sigma).
        StateAgeCov = "state+age+cov",
    }
}

/// Features per system of the learned scheduler's scorer (scheduler/learned.rs).
pub const SCHEDULER_FEATURES: usize = 6;

/// tr(Q E) for row-major D x D blocks, the expected quadratic cost x^T Q x of a zero-mean x of
/// covariance E, summed over (i, j) in row-major order (here beside the observations that read it,
/// below the config in the crate's layers).
pub fn trace_prod(q: &[f64], e: &[f64], d: usize) -> f64 {
    let mut t = 0.0;
    for i in 0..d {
        for j in 0..d {
            t += q[i * d + j] * e[j * d + i];
        }
    }
    t
}

/// Class descriptors per system that a scorer may take after its features (issue 30).
pub const CLASS_FEATURES: usize = 3;

/// The class descriptors of a system (docs/model.md, "Learned scheduling"), constant over a
/// run, so that one scorer can tell the classes of a fleet apart:
/// - asinh(100 ln rho(A)), rho(A) the spectral radius of the plant's (linearized) A: the growth
///   exponent over 100 slots, > 0 for an unstable plant;
/// - asinh(1000 tr(Q W)): the cost the plant noise adds per slot;
/// - log10 g, g the uplink's mean channel power gain (minus the path loss in bels).
///
/// Each is O(1) over the shipped family's ranges (alpha 0.001 to 0.007, noise 0.005 to 0.06,
/// path loss 0 to 15 dB). `a`, `q` and `w` are D x D row-major.
pub fn class_features(
    d: usize,
    a: &[f64],
    q: &[f64],
    w: &[f64],
    gain: f64,
) -> [f64; CLASS_FEATURES] {
    let rho = nalgebra::DMatrix::from_row_slice(d, d, a)
        .complex_eigenvalues()
        .iter()
        .fold(0.0f64, |r, l| r.max(l.norm()));
    [
        (100.0 * rho.max(f64::MIN_POSITIVE).ln()).asinh(),
        (1000.0 * trace_prod(q, w, d)).asinh(),
        gain.log10(),
    ]
}

impl PolicyInput {
    pub fn parse(name: &str) -> Result<Self> {
        Self::from_name(name)
    }

    /// Inputs beyond the D state entries.
    pub fn extra(self) -> usize {
        self as usize
    }
}

/// ln(beta): 0 for a state received in this slot.
#[inline]
pub fn age_feature(beta: f64) -> f64 {
    beta.max(1.0).ln()
}

/// ln(1 + tr Sigma).
#[inline]
pub fn cov_feature(trace: f64) -> f64 {
    trace.max(0.0).ln_1p()
}

/// The policy input into `out`: `x`, then the features `input` asks for.
#[inline]
pub fn fill(input: PolicyInput, x: &[f64], beta: f64, cov_trace: f64, out: &mut Vec<f64>) {
    out.clear();
    out.extend_from_slice(x);
    if input.extra() >= 1 {
        out.push(age_feature(beta));
    }
    if input.extra() >= 2 {
        out.push(cov_feature(cov_trace));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_are_zero_for_a_fresh_exact_state() {
        let mut out = Vec::new();
        fill(PolicyInput::StateAgeCov, &[1.0, -2.0], 1.0, 0.0, &mut out);
        assert_eq!(out, vec![1.0, -2.0, 0.0, 0.0]);
        fill(PolicyInput::State, &[1.0, -2.0], 7.0, 3.0, &mut out);
        assert_eq!(out, vec![1.0, -2.0]);
        fill(PolicyInput::StateAge, &[0.5], 21.0, 3.0, &mut out);
        assert_eq!(out, vec![0.5, 21f64.ln()]);
    }

    /// Closed forms: a diagonal A's spectral radius is its largest |entry|; a rotation's is 1.
    #[test]
    fn class_features_closed_forms() {
        let (q, w) = ([1.0, 0.0, 0.0, 2.0], [1e-3, 0.0, 0.0, 5e-4]);
        let c = class_features(2, &[1.02, 0.0, 0.0, -0.5], &q, &w, 0.1);
        assert!((c[0] - (100.0 * 1.02f64.ln()).asinh()).abs() < 1e-14);
        assert!((c[1] - 2f64.asinh()).abs() < 1e-15);
        assert!((c[2] + 1.0).abs() < 1e-15);
        let (s, co) = 0.3f64.sin_cos();
        let rot = class_features(2, &[co, -s, s, co], &q, &w, 1.0);
        assert!(rot[0].abs() < 1e-12 && rot[2] == 0.0);
        let zero = class_features(2, &[0.0; 4], &q, &[0.0; 4], 1.0);
        assert!(zero[0].is_finite() && zero[0] < -10.0 && zero[1] == 0.0);
    }

    #[test]
    fn names_round_trip() {
        for &n in PolicyInput::NAMES {
            assert_eq!(PolicyInput::parse(n).unwrap().name(), n);
        }
        assert!(PolicyInput::parse("age").is_err());
    }
}
