//! tailcore: the pure-Rust core of tailwncs.
//!
//! Kernels for communication-and-control co-design of wireless networked control systems
//! (MMSE reception, GPR prediction, ARIMA, DARE/LQR, discrete Lyapunov, the Upsilon/Gamma
//! scheduling bound, drift-plus-penalty scheduling) and the whole-horizon simulator that runs
//! them for many runs and systems in one call. No pyo3 here: the bindings live in `tailcore-py`.

pub mod arima;
pub mod channel;
pub mod draws;
pub mod error;
pub mod fastmath;
pub mod gpr;
pub mod lyapunov;
pub mod policy;
pub mod predictor;
pub mod rng;
pub mod scheduler;
pub mod sim;

pub use error::{Error, Result};
