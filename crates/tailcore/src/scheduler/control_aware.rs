//! Control-aware drift-plus-penalty scheduler (eq. 20-22): per-system virtual queues Q_B (AoI),
//! Q_P (power) and Q_C (stability, fed G_l(c) of eq. 21); the eligible system of smallest
//! negative weight Q_P p_hat - Q_C - Q_B beta(k-1) transmits, or nobody (on C sub-channels, the
//! C least negative).

use super::{
    ca_update, ca_weight, least_negative, want, CaParams, Outcome, Queues, Schedule, SlotView,
};
use crate::config::SimConfig;

pub struct ControlAware {
    prm: CaParams,
    queues: Vec<Queues>,
    weights: Vec<f64>,
}

impl ControlAware {
    /// Queues start at (B_max, 1, 1) with B_max = the horizon K (docs/design.md, "Control-aware scheduler").
    pub fn new(prm: CaParams, systems: usize) -> Self {
        ControlAware {
            prm,
            queues: vec![Queues::initial(prm.b_max); systems],
            weights: vec![0.0; systems],
        }
    }
}

impl Schedule for ControlAware {
    fn from_config(cfg: &SimConfig) -> Self {
        ControlAware::new(
            CaParams {
                v: cfg.scheduler.v,
                psi_beta: cfg.comm.psi_beta,
                psi_p: cfg.comm.psi_p,
                b_max: cfg.run.horizon as f64,
            },
            cfg.systems.len(),
        )
    }

    fn needs_bound(&self) -> bool {
        true
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        for (m, w) in self.weights.iter_mut().enumerate() {
            *w = ca_weight(&self.queues[m], view.p_hat[m], view.beta[m]);
        }
        least_negative(&self.weights, view.eligible, want(view), out);
    }

    fn update(&mut self, out: &Outcome<'_>) {
        for (m, q) in self.queues.iter_mut().enumerate() {
            let ap = if out.sent[m] { out.p_sent[m] } else { 0.0 };
            let xi = if out.received[m] { 1.0 } else { 0.0 };
            ca_update(q, &self.prm, out.beta[m], ap, xi, out.bound[m]);
        }
    }
}
