//! Round robin: system k mod M transmits in slot k, blind to the channel; on C sub-channels the
//! next C systems, (k C + i) mod M for i < min(C, M).

use super::{round_robin, Schedule, SlotView};
use crate::config::SimConfig;

pub struct RoundRobin;

impl Schedule for RoundRobin {
    fn from_config(_cfg: &SimConfig) -> Self {
        RoundRobin
    }

    fn blind(&self) -> bool {
        true
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        let m = view.beta.len();
        for i in 0..view.channels.min(m) {
            out.push(round_robin(view.k * view.channels + i, m));
        }
    }
}
