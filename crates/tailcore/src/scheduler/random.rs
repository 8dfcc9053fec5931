//! Uniformly random systems each slot, blind to the channel: min(C, M) distinct ones, the i-th
//! drawn uniformly from those not yet drawn (in index order) with the slot's i-th uniform.

use super::{Schedule, SlotView};
use crate::config::SimConfig;

pub struct RandomScheduler;

impl Schedule for RandomScheduler {
    fn from_config(_cfg: &SimConfig) -> Self {
        RandomScheduler
    }

    fn blind(&self) -> bool {
        true
    }

    fn choose(
        &mut self,
        view: &SlotView<'_>,
        uniform: &mut dyn FnMut() -> f64,
        out: &mut Vec<usize>,
    ) {
        let m = view.beta.len();
        for i in 0..view.channels.min(m) {
            let left = m - i;
            let j = ((uniform() * left as f64) as usize).min(left - 1);
            // The j-th system (0-based) not drawn yet.
            let pick = (0..m).filter(|s| !out.contains(s)).nth(j).unwrap_or(0);
            out.push(pick);
        }
    }
}
