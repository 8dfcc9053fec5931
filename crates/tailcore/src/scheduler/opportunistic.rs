//! Opportunistic scheduling: the Whittle index weighed by this slot's channel (docs/model.md
//! decision 31). After Liu, Chong and Shroff ("A framework for opportunistic scheduling in
//! wireless networks", Computer Networks 2003), whose rules serve a user when its channel is good
//! relative to its own average, and Gatsis, Pajic, Ribeiro and Pappas ("Opportunistic control over
//! shared wireless channels", IEEE TAC 2015), where the access decision weighs a loop's need by
//! its current channel state.
//!
//! Each eligible system m scores W_m(h_m) r_m(k), with W the Whittle index of whittle.rs (with
//! each system's success probability under `loss_aware`) and r_m(k) = ||H_m(k)||_F^2 / (g_m D^2)
//! its best channel's power gain this slot over its mean: among loops of equal need, the one at a
//! peak of its own fading goes first. Under fixed power a stronger channel leaves a smaller MMSE
//! error V; under truncated inversion it costs less power. The channel-blind index is the rule
//! with r = 1. Loops past their critical loss rate keep their infinite index and go first, oldest
//! first.

use super::whittle::{choose_by_index, Whittle};
use super::{Outcome, Schedule, SlotView};
use crate::config::SimConfig;

pub struct Opportunistic {
    index: Whittle,
    score: Vec<f64>,
}

impl Schedule for Opportunistic {
    fn from_config(cfg: &SimConfig) -> Self {
        Opportunistic {
            index: <Whittle as Schedule>::from_config(cfg),
            score: vec![0.0; cfg.systems.len()],
        }
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        for (m, s) in self.score.iter_mut().enumerate() {
            let w = self.index.index[m];
            // An infinite index stays infinite (a zero gain is not eligible anyway).
            *s = if w == f64::INFINITY {
                w
            } else {
                w * view.rel_gain[m]
            };
        }
        choose_by_index(&self.score, view, out);
    }

    fn update(&mut self, out: &Outcome<'_>) {
        self.index.update(out);
    }
}
