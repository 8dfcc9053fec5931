//! Typed errors of the core. The bindings map each variant to its own Python exception class.

use thiserror::Error;

/// Every failure a kernel or the simulator can report. No code path of the core panics on user input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// A parameter has the wrong shape, is non-finite, or is outside its domain.
    #[error("invalid `{param}`: expected {expected}, got {got}")]
    InvalidInput {
        param: String,
        expected: String,
        got: String,
    },
    /// An unknown component name (channel, power policy, scheduler, predictor, plant, policy kind).
    #[error("invalid `{param}`: expected {expected}, got {got}")]
    UnknownComponent {
        param: String,
        expected: String,
        got: String,
    },
    /// A matrix that must be symmetric positive definite is not (Cholesky failed).
    #[error("`{param}` is not positive definite")]
    NotPositiveDefinite { param: String },
    /// A closed-loop matrix that must be Schur stable (spectral radius < 1) is not.
    #[error("`{param}` is not Schur stable: spectral radius >= 1")]
    NotSchurStable { param: String },
    /// The DARE has no stabilizing solution for the given (A, B, Q, R).
    #[error("the DARE has no stabilizing solution: {reason}")]
    NoStabilizingSolution { reason: String },
    /// A matrix that must be invertible is singular.
    #[error("`{param}` is singular")]
    Singular { param: String },
    /// The caller cancelled the computation (Ctrl-C).
    #[error("cancelled")]
    Cancelled,
    /// A size that drives memory or time exceeds what the machine can hold or a documented cap.
    #[error("invalid `{param}`: needs {needed}, above the limit of {limit}")]
    ResourceLimit {
        param: String,
        needed: String,
        limit: String,
    },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn invalid(param: &str, expected: impl Into<String>, got: impl Into<String>) -> Self {
        Error::InvalidInput {
            param: param.to_string(),
            expected: expected.into(),
            got: got.into(),
        }
    }
}

impl Error {
    /// The same error with its parameter name rewritten by `f` (e.g. to add a batch index or the
    /// path of a nested field); a DARE failure, which names no parameter, gets `f("")` prefixed.
    pub fn map_param(self, f: impl Fn(&str) -> String) -> Self {
        match self {
            Error::InvalidInput {
                param,
                expected,
                got,
            } => Error::InvalidInput {
                param: f(&param),
                expected,
                got,
            },
            Error::UnknownComponent {
                param,
                expected,
                got,
            } => Error::UnknownComponent {
                param: f(&param),
                expected,
                got,
            },
            Error::NotPositiveDefinite { param } => Error::NotPositiveDefinite { param: f(&param) },
            Error::NotSchurStable { param } => Error::NotSchurStable { param: f(&param) },
            Error::Singular { param } => Error::Singular { param: f(&param) },
            Error::Cancelled => Error::Cancelled,
            Error::ResourceLimit {
                param,
                needed,
                limit,
            } => Error::ResourceLimit {
                param: f(&param),
                needed,
                limit,
            },
            Error::NoStabilizingSolution { reason } => Error::NoStabilizingSolution {
                reason: format!("{}{reason}", f("")),
            },
        }
    }

    pub fn resource(param: &str, needed: impl Into<String>, limit: impl Into<String>) -> Self {
        Error::ResourceLimit {
            param: param.to_string(),
            needed: needed.into(),
            limit: limit.into(),
        }
    }

    pub fn unknown(param: &str, expected: impl Into<String>, got: impl Into<String>) -> Self {
        Error::UnknownComponent {
            param: param.to_string(),
            expected: expected.into(),
            got: got.into(),
        }
    }
}

/// Rejects NaN and infinities in `values`, naming `param`.
pub fn check_finite<'a>(param: &str, values: impl IntoIterator<Item = &'a f64>) -> Result<()> {
    for v in values {
        if !v.is_finite() {
            return Err(Error::invalid(param, "finite values", format!("{v}")));
        }
    }
    Ok(())
}

/// Requires `value > 0` (and finite), naming `param`.
pub fn check_positive(param: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            param,
            "a finite value > 0",
            format!("{value}"),
        ))
    }
}

/// Requires `value >= 0` (and finite), naming `param`.
pub fn check_nonnegative(param: &str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            param,
            "a finite value >= 0",
            format!("{value}"),
        ))
    }
}

/// "one of 'a', 'b', 'c'": the expected part of an unknown-name error.
pub fn one_of(names: &[&str]) -> String {
    let quoted: Vec<String> = names.iter().map(|n| format!("'{n}'")).collect();
    format!("one of {}", quoted.join(", "))
}
