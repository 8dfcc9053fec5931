//! Drift-plus-penalty with the expected control cost as the penalty (docs/model.md, decision 23;
//! Neely, "Stochastic network optimization with application to communication and queueing
//! systems", 2010, ch. 3-4).
//!
//! Problem: minimise the time-average expected control cost subject to a time-average AoI budget
//! per system, mean beta_m <= A_bar, and a power budget, mean sum_m a_m p_hat_m <= P_bar.
//! Virtual queues Z_m (AoI) and Z_P (power) turn the constraints into queue stability:
//!   Z_m <- max(Z_m + beta_m(k) - A_bar, 0),   Z_P <- max(Z_P + sum_m a_m p_hat_m - P_bar, 0).
//! With L = (sum_m Z_m^2 + Z_P^2)/2 the drift is at most B + sum_m Z_m (beta_m(k) - A_bar) +
//! Z_P (sum_m a_m p_hat_m - P_bar). The penalty is V times the expected cost of the next H slots,
//! which a reception of system m lowers by its value of information VoI_m (voi.rs). Receiving m
//! makes beta_m(k) = 1 instead of beta_m(k-1) + 1, so the terms of drift + V penalty that depend
//! on the decision are sum_m a_m w_m with
//!   w_m = Z_P p_hat_m - Z_m beta_m(k-1) - V VoI_m,
//! minimised by the eligible system of least weight if that weight is negative, else by silence
//! (on C sub-channels, by the C least negative).
//! Large V favours the control cost; small V the budgets, so V moves along a cost/AoI/power curve.
//! With `loss_aware` the value is VoI_m / p_m, as in voi.rs.

use super::{want, Outcome, Schedule, SlotView};
use crate::config::SimConfig;

pub struct Dpp {
    pub v: f64,
    pub horizon: usize,
    pub aoi_budget: f64,
    pub power_budget: f64,
    /// Z_m, one per system, and Z_P.
    pub z_age: Vec<f64>,
    pub z_power: f64,
    weights: Vec<f64>,
    /// 1/p_m per system, with `loss_aware` (voi.rs).
    pub inv_success: Option<Vec<f64>>,
}

impl Dpp {
    pub fn new(v: f64, horizon: usize, aoi_budget: f64, power_budget: f64, systems: usize) -> Self {
        Dpp {
            v,
            horizon,
            aoi_budget,
            power_budget,
            z_age: vec![0.0; systems],
            z_power: 0.0,
            weights: vec![0.0; systems],
            inv_success: None,
        }
    }
}

impl Schedule for Dpp {
    fn from_config(cfg: &SimConfig) -> Self {
        let sc = &cfg.scheduler;
        let mut dpp = Dpp::new(
            sc.v,
            sc.voi_horizon,
            sc.dpp_aoi_budget,
            sc.dpp_power_budget,
            cfg.systems.len(),
        );
        dpp.inv_success = super::voi::inverse_success(cfg);
        dpp
    }

    fn pricing(&self) -> Option<usize> {
        Some(self.horizon)
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        let value = view.loops.map(|l| l.value.as_slice()).unwrap_or(&[]);
        for (m, w) in self.weights.iter_mut().enumerate() {
            let mut voi = value.get(m).copied().unwrap_or(0.0);
            if let Some(w) = &self.inv_success {
                voi *= w[m];
            }
            *w = self.z_power * view.p_hat[m] - self.z_age[m] * view.beta[m] - self.v * voi;
        }
        super::least_negative(&self.weights, view.eligible, want(view), out);
    }

    fn update(&mut self, out: &Outcome<'_>) {
        let mut power = 0.0;
        for (m, z) in self.z_age.iter_mut().enumerate() {
            *z = (*z + out.beta[m] - self.aoi_budget).max(0.0);
            if out.sent[m] {
                power += out.p_sent[m];
            }
        }
        self.z_power = (self.z_power + power - self.power_budget).max(0.0);
    }
}
