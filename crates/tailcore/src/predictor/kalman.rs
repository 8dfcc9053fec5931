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
        self.x = model.a * base + model.b * obs.u;
        self.p = model.a * p * model.a.transpose() + model.w;
    }
}
