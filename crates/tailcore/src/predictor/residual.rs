//! Action-aware GPR (beyond the paper): the controller rolls its model (A, B) forward from the
//! last reception with the actions it applied, and a GP over the model's per-step residuals
//! corrects that rollout. With the GP switched off (h -> 0) it is the open-loop model predictor
//! (`kalman.rs`).
//!
//! At a reception x_tilde in slot k, the last anchor (slot k_a, state x_a) having been rolled
//! forward to x_plain(k) with the model and the applied actions, the gap's residual is
//! e = x_tilde - x_plain(k). It is divided over the g = k - k_a steps of the gap as the constant
//! per-step residual r that reproduces it under the model, sum_{i<g} A^i r = e (so r = e for
//! g = 1; if that sum of powers is singular, r = e / g), and recorded at the gap's centre
//! (k_a + 1 + k) / 2, the mean time of the steps it averages. Between receptions:
//! x_hat' = A x_hat + B u + r_hat(k + 1), with r_hat the GP mean, and
//! Psi = P + diag(GP variance at k), P' = A P A^T + W from P = V at the reception (0 at x_0).

use super::gpr::Factor;
use super::{Context, Model, Observation, Predict, PredictionOut};
use crate::config::SimConfig;
use crate::gpr::{GprHyper, Kernel};
use nalgebra::{SMatrix, SVector};
use std::collections::VecDeque;

pub struct ResidualGpr<const D: usize> {
    kernel: Kernel,
    hyper: GprHyper,
    window: usize,
    /// Residual samples (time, per-step residual), oldest first.
    entries: VecDeque<(f64, SVector<f64, D>)>,
    /// The GP over the residual samples; `None` before the first sample (mean and variance 0).
    factor: Option<Factor<D>>,
    stale: bool,
    anchor_k: usize,
    /// The model rollout from the anchor without corrections (to measure the next gap's residual).
    plain: SVector<f64, D>,
    /// The corrected rollout: the prediction.
    x: SVector<f64, D>,
    p: SMatrix<f64, D, D>,
}

impl<const D: usize> ResidualGpr<D> {
    pub fn new(kernel: Kernel, hyper: GprHyper, window: usize, x0: SVector<f64, D>) -> Self {
        ResidualGpr {
            kernel,
            hyper,
            window,
            entries: VecDeque::new(),
            factor: None,
            stale: false,
            anchor_k: 0,
            plain: x0,
            x: x0,
            p: SMatrix::zeros(),
        }
    }

    fn refactor(&mut self) {
        let t: Vec<f64> = self.entries.iter().map(|(t, _)| *t).collect();
        let e = &self.entries;
        self.factor = if t.is_empty() {
            None
        } else {
            Factor::build(&t, |i, d| e[i].1[d], self.hyper, self.kernel)
        };
        self.stale = false;
    }

    /// GP mean and latent variance of the residual at `t` (zero without samples).
    fn residual(&mut self, t: f64) -> (SVector<f64, D>, f64) {
        if self.stale {
            self.refactor();
        }
        let Some(f) = &self.factor else {
            return (SVector::zeros(), 0.0);
        };
        let mut mean = [0.0; D];
        let var = f.predict_into(t, &mut mean);
        (SVector::from_column_slice(&mean), var)
    }
}

impl<const D: usize, const N: usize> Predict<D, N> for ResidualGpr<D> {
    fn from_config(cfg: &SimConfig, x0: SVector<f64, D>) -> Self {
        let g = &cfg.predictor.gpr;
        ResidualGpr::new(g.kernel, g.hyper, g.window, x0)
    }

    fn predict(&mut self, k: usize, _ctx: &mut Context<'_, '_, D, N>) -> PredictionOut<D> {
        let (_, var) = self.residual(k as f64);
        (self.x, self.p + SMatrix::<f64, D, D>::identity() * var)
    }

    fn observe(&mut self, obs: &Observation<D, N>, model: &Model<'_, D, N>) {
        if let Some((xt, v)) = obs.fresh {
            let g = obs.k - self.anchor_k;
            if g >= 1 {
                let e = xt - self.plain;
                let mut s = SMatrix::<f64, D, D>::zeros();
                let mut ap = SMatrix::<f64, D, D>::identity();
                for _ in 0..g {
                    s += ap;
                    ap = model.a * ap;
                }
                let r = s.try_inverse().map_or(e / g as f64, |si| si * e);
                if r.iter().all(|v| v.is_finite()) {
                    if self.entries.len() == self.window {
                        self.entries.pop_front();
                    }
                    let centre = (self.anchor_k + 1 + obs.k) as f64 / 2.0;
                    self.entries.push_back((centre, r));
                    self.stale = true;
                }
            }
            self.anchor_k = obs.k;
            self.plain = xt;
            self.x = xt;
            self.p = v;
        }
        let (r_next, _) = self.residual((obs.k + 1) as f64);
        let drive = model.b * obs.u;
        self.plain = model.a * self.plain + drive;
        self.x = model.a * self.x + drive + r_next;
        self.p = model.a * self.p * model.a.transpose() + model.w;
    }
}
