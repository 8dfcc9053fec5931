//! Open-loop model predictor: rolls the model forward with the applied actions from the last
//! reception, x_hat' = A x + B u, P' = A P A^T + W, restarting from (x_tilde, V) at a reception
//! (without fusing the prior). P_0 = 0 since x_0 is known.

use super::{Context, Model, Observation, Predict, PredictionOut};
use crate::config::SimConfig;
use nalgebra::{SMatrix, SVector};

pub struct KalmanPredictor<const D: usize> {
    x: SVector<f64, D>,
    p: SMatrix<f64, D, D>,
}

impl<const D: usize> KalmanPredictor<D> {
    pub fn new(x0: SVector<f64, D>) -> Self {
        KalmanPredictor {
            x: x0,
            p: SMatrix::zeros(),
        }
    }
}

impl<const D: usize, const N: usize> Predict<D, N> for KalmanPredictor<D> {
    fn from_config(_cfg: &SimConfig, x0: SVector<f64, D>) -> Self {
        KalmanPredictor::new(x0)
    }

    fn predict(&mut self, _k: usize, _ctx: &mut Context<'_, '_, D, N>) -> PredictionOut<D> {
        (self.x, self.p)
    }

    fn observe(&mut self, obs: &Observation<D, N>, model: &Model<'_, D, N>) {
        let (base, p) = match obs.fresh {
            Some((xt, v)) => (xt, v),
            None => (self.x, obs.psi),
        };
        (self.x, self.p) = linear_step(model, &base, &p, &obs.u);
    }
}

/// One step of the linear model from (x, P) with action u: (A x + B u, A P A^T + W). Shared with
/// `ekf` on a linear plant, so that the two are the same operations and agree bit for bit.
#[inline]
pub(crate) fn linear_step<const D: usize, const N: usize>(
    model: &Model<'_, D, N>,
    x: &SVector<f64, D>,
    p: &SMatrix<f64, D, D>,
    u: &SVector<f64, N>,
) -> (SVector<f64, D>, SMatrix<f64, D, D>) {
    (
        model.a * x + model.b * u,
        model.a * p * model.a.transpose() + model.w,
    )
}
