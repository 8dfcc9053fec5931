//! No prediction (variant V1): the scheduler sees the last received estimate with Psi = W, and
//! the controller applies u = 0 in slots without a fresh state.

use super::{Context, Model, Observation, Predict, PredictionOut};
use crate::config::SimConfig;
use nalgebra::SVector;

pub struct NoPrediction<const D: usize>;

impl<const D: usize, const N: usize> Predict<D, N> for NoPrediction<D> {
    fn from_config(_cfg: &SimConfig, _x0: SVector<f64, D>) -> Self {
        NoPrediction
    }

    fn predict(&mut self, _k: usize, ctx: &mut Context<'_, '_, D, N>) -> PredictionOut<D> {
        (ctx.last_rx, *ctx.model.w)
    }

    fn observe(&mut self, _obs: &Observation<D, N>, _model: &Model<'_, D, N>) {}
}
