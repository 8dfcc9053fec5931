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

    #[test]
    fn names_round_trip() {
        for &n in PolicyInput::NAMES {
            assert_eq!(PolicyInput::parse(n).unwrap().name(), n);
        }
        assert!(PolicyInput::parse("age").is_err());
    }
}
