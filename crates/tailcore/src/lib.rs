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

/// Declares a field-less enum with the name of each variant and its table (`NAMES`, `ALL`,
/// `PARAM`), `name` and `from_name` (an unknown name is an error naming `$param` and listing the
/// table): the one place a kind's names are written, exported to Python by the bindings.
macro_rules! named_kinds {
    ($(#[$meta:meta])* pub enum $kind:ident ($param:literal) {
        $($(#[$vmeta:meta])* $variant:ident = $name:literal,)+
    }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum $kind {
            $($(#[$vmeta])* $variant,)+
        }

        impl $kind {
            /// Every variant, in the order of `NAMES`.
            pub const ALL: &'static [$kind] = &[$($kind::$variant),+];
            /// The name of every variant, as Python, the command line and errors spell it.
            pub const NAMES: &'static [&'static str] = &[$($name),+];
            /// The parameter this kind is given by.
            pub const PARAM: &'static str = $param;

            pub fn name(self) -> &'static str {
                match self {
                    $($kind::$variant => $name,)+
                }
            }

            pub fn from_name(name: &str) -> $crate::error::Result<Self> {
                match name {
                    $($name => Ok($kind::$variant),)+
                    other => Err($crate::error::Error::unknown(
                        $param,
                        $crate::error::one_of(Self::NAMES),
                        format!("{other:?}"),
                    )),
                }
            }
        }

        /// A kind deserializes from its name (the typed configuration's boundary); an unknown
        /// name is `wire::unknown_name`'s error, listing `NAMES`.
        impl<'de> serde::Deserialize<'de> for $kind {
            fn deserialize<De: serde::Deserializer<'de>>(de: De) -> ::std::result::Result<Self, De::Error> {
                let name = <String as serde::Deserialize>::deserialize(de)?;
                Self::from_name(&name)
                    .map_err(|_| $crate::wire::unknown_name(&name, Self::NAMES))
            }
        }
    };
}

/// `$f::<D, N>(args)` for the (state, action) dimensions the core is compiled for
/// (1 <= D <= 4, 1 <= N <= 2), else `$fallback`: the one list of them, used by the driver, the
/// environments and the bindings.
#[macro_export]
macro_rules! dispatch_dims {
    (($d:expr, $n:expr), $f:ident, $fallback:expr, $($arg:expr),* $(,)?) => {
        match ($d, $n) {
            (1, 1) => $f::<1, 1>($($arg),*),
            (1, 2) => $f::<1, 2>($($arg),*),
            (2, 1) => $f::<2, 1>($($arg),*),
            (2, 2) => $f::<2, 2>($($arg),*),
            (3, 1) => $f::<3, 1>($($arg),*),
            (3, 2) => $f::<3, 2>($($arg),*),
            (4, 1) => $f::<4, 1>($($arg),*),
            (4, 2) => $f::<4, 2>($($arg),*),
            _ => $fallback,
        }
    };
}

/// The schedulers: `Variant module::Type "name"`, one line each. This is the one table of them:
/// `config.rs` declares `SchedulerKind` from it (with its names, exported to Python), and
/// `scheduler/mod.rs` the `Scheduler` enum, its modules and its dispatch. Adding a scheduler is
/// its file under `scheduler/` (a type implementing `scheduler::Schedule`, with its
/// `from_config`) and one line here.
macro_rules! schedulers {
    ($then:ident) => {
        $then! {
            RoundRobin round_robin::RoundRobin "round_robin",
            ControlAware control_aware::ControlAware "control_aware",
            MaxAge max_age::MaxAge "max_age",
            Random random::RandomScheduler "random",
            Voi voi::Voi "voi",
            Whittle whittle::Whittle "whittle",
            Opportunistic opportunistic::Opportunistic "opportunistic",
            Dpp dpp::Dpp "dpp",
            Learned learned::Learned "learned",
            External external::External "external",
        }
    };
}

/// The predictors: `Variant module::Type "name"`, one line each, the one table of them (as
/// `schedulers!`): `config.rs` declares `PredictorKind`, `predictor/mod.rs` the `Predictor`
/// enum and its dispatch. Adding a predictor is its file under `predictor/` (a type generic over
/// the state dimension `D` implementing `predictor::Predict`, with its `from_config`) and one
/// line here.
macro_rules! predictors {
    ($then:ident) => {
        $then! {
            None none::NoPrediction "none",
            Arima arima::ArimaPredictor "arima",
            Gpr gpr::GprPredictor "gpr",
            GprResidual residual::ResidualGpr "gpr_residual",
            Kalman kalman::KalmanPredictor "kalman",
            Ekf ekf::EkfPredictor "ekf",
        }
    };
}

pub mod arima;
pub mod channel;
pub mod config;
pub mod cost;
pub mod draws;
pub mod error;
pub mod fastmath;
pub mod gpr;
pub mod information;
pub mod lyapunov;
pub mod network;
pub mod observation;
pub mod output;
pub mod plant;
pub mod policy;
pub mod predictor;
pub mod prepared;
pub mod rng;
pub mod sched_env;
pub mod scheduler;
pub mod sim;
pub mod simd;
pub mod slot;
pub mod wire;

pub use error::{Error, Result};
