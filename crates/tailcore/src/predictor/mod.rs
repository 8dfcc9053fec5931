//! State predictors of the controllers (Section IV-B): what each controller believes about its
//! plant in a slot without a fresh state. One file per predictor, one small interface:
//! `predict(k) -> (x_hat, Psi)` before the slot's reception, `observe(..)` after the slot.

use crate::arima::ArimaWorkspace;
use crate::config::{PlantKind, PredictorKind, SimConfig};
use crate::draws::Draws;
use nalgebra::{SMatrix, SVector};

/// The controller's model of its plant: `a`, `b` its linear model (for the mountain car, the
/// linearization at the equilibrium), `plant` the plant's own map (the `ekf` predictor rolls it).
pub struct Model<'a, const D: usize, const N: usize> {
    pub plant: PlantKind,
    pub a: &'a SMatrix<f64, D, D>,
    pub b: &'a SMatrix<f64, D, N>,
    /// Plant-noise covariance W.
    pub w: &'a SMatrix<f64, D, D>,
}

/// Scratch buffers shared by the predictors of one run.
#[derive(Default)]
pub struct Scratch {
    pub arima: ArimaWorkspace,
    pub series: Vec<f64>,
    pub t: Vec<f64>,
    pub y: Vec<f64>,
    pub restarts: Vec<f64>,
}

/// What a predictor may use to predict slot `k` of system `m`.
pub struct Context<'c, 'd, const D: usize, const N: usize> {
    pub model: Model<'c, D, N>,
    pub m: usize,
    /// The last received estimate (x0 before the first reception).
    pub last_rx: SVector<f64, D>,
    pub draws: &'c mut Draws<'d>,
    pub scratch: &'c mut Scratch,
}

/// One slot as the controller saw it.
pub struct Observation<const D: usize, const N: usize> {
    pub k: usize,
    /// (x_tilde, V) of a successful reception in this slot.
    pub fresh: Option<(SVector<f64, D>, SMatrix<f64, D, D>)>,
    /// The state the controller used: x_tilde after a reception, else its prediction.
    pub used: SVector<f64, D>,
    /// The action applied.
    pub u: SVector<f64, N>,
    /// The slot's prediction covariance Psi.
    pub psi: SMatrix<f64, D, D>,
}

/// The interface every predictor implements.
pub trait Predict<const D: usize, const N: usize> {
    /// The predictor of a system starting at `x0`, with the options of a validated `cfg` (its
    /// factory).
    fn from_config(cfg: &SimConfig, x0: SVector<f64, D>) -> Self
    where
        Self: Sized;
    /// (x_hat, Psi) for slot k, from what the controller knows before this slot's reception.
    fn predict(&mut self, k: usize, ctx: &mut Context<'_, '_, D, N>) -> PredictionOut<D>;
    /// Learns from the finished slot.
    fn observe(&mut self, obs: &Observation<D, N>, model: &Model<'_, D, N>);
}

pub type PredictionOut<const D: usize> = (SVector<f64, D>, SMatrix<f64, D, D>);

macro_rules! declare_predictors {
    ($($variant:ident $module:ident :: $ty:ident $name:literal,)+) => {
        $(pub mod $module;)+

        /// The predictors, dispatched statically (the table is `predictors!` in lib.rs).
        pub enum Predictor<const D: usize, const N: usize> {
            $($variant($module::$ty<D>),)+
        }

        impl<const D: usize, const N: usize> Predictor<D, N> {
            /// The predictor `kind` of a system starting at `x0`, built by its own
            /// `Predict::from_config` with the options of `cfg`.
            pub fn from_config(cfg: &SimConfig, kind: PredictorKind, x0: SVector<f64, D>) -> Self {
                match kind {
                    $(PredictorKind::$variant => {
                        Predictor::$variant(<$module::$ty<D> as Predict<D, N>>::from_config(cfg, x0))
                    })+
                }
            }

            pub fn predict(&mut self, k: usize, ctx: &mut Context<'_, '_, D, N>) -> PredictionOut<D> {
                match self {
                    $(Predictor::$variant(p) => p.predict(k, ctx),)+
                }
            }

            pub fn observe(&mut self, obs: &Observation<D, N>, model: &Model<'_, D, N>) {
                match self {
                    $(Predictor::$variant(p) => p.observe(obs, model),)+
                }
            }
        }
    };
}
predictors!(declare_predictors);

impl<const D: usize, const N: usize> Predictor<D, N> {
    /// Whether the controller acts on a prediction when no fresh state arrived (V1 does not:
    /// without a predictor it applies u = 0).
    pub fn acts_without_reception(&self) -> bool {
        !matches!(self, Predictor::None(_))
    }
}
