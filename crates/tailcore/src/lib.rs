//! tailcore: the pure-Rust core of tailwncs.
//!
//! Kernels for communication-and-control co-design of wireless networked control systems
//! (MMSE reception, GPR prediction, ARIMA, DARE/LQR, discrete Lyapunov, the Upsilon/Gamma
//! scheduling bound, drift-plus-penalty scheduling) and the whole-horizon simulator that runs
//! them for many runs and systems in one call. No pyo3 here: the bindings live in `tailcore-py`.

/// Calls `$f::<N>(args)` for 1 <= n <= 10 (N = n), else `$fallback`: one copy of a small-size
/// kernel per size, so its loops have constant trip counts (the same operations: the same bits).
/// Defined before the modules so that every one of them can use it.
macro_rules! with_const_n {
    ($n:expr, $f:ident, $fallback:expr, $($arg:expr),*) => {
        match $n {
            1 => $f::<1>($($arg),*),
            2 => $f::<2>($($arg),*),
            3 => $f::<3>($($arg),*),
            4 => $f::<4>($($arg),*),
            5 => $f::<5>($($arg),*),
            6 => $f::<6>($($arg),*),
            7 => $f::<7>($($arg),*),
            8 => $f::<8>($($arg),*),
            9 => $f::<9>($($arg),*),
            10 => $f::<10>($($arg),*),
            _ => $fallback,
        }
    };
}

pub mod arima;
pub mod channel;
pub mod draws;
pub mod error;
pub mod fastmath;
pub mod gpr;
pub mod lyapunov;
pub mod observation;
pub mod policy;
pub mod predictor;
pub mod rng;
pub mod sched_env;
pub mod scheduler;
pub mod sim;
pub mod simd;
pub mod slot;

pub use error::{Error, Result};
