//! Max-age: the eligible systems of largest AoI (ties to the lowest index), C of them on C
//! sub-channels.

use super::{top_by, want, Schedule, SlotView};
use crate::config::SimConfig;

pub struct MaxAge;

impl Schedule for MaxAge {
    fn from_config(_cfg: &SimConfig) -> Self {
        MaxAge
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        top_by(view.beta, view.eligible, want(view), out, |a, b| a > b);
    }
}
