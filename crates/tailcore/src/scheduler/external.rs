//! Decisions made outside the core: the scheduling environment (sched_env.rs) writes each slot's
//! ranking itself (an RL agent, or a rule written in Python); the run prices every loop so the
//! environment can show what the base station knows.

use super::{Schedule, SlotView};
use crate::config::SimConfig;

pub struct External {
    pub horizon: usize,
}

impl Schedule for External {
    fn from_config(cfg: &SimConfig) -> Self {
        External {
            horizon: cfg.scheduler.voi_horizon,
        }
    }

    fn pricing(&self) -> Option<usize> {
        Some(self.horizon)
    }

    fn choose(&mut self, _v: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, _out: &mut Vec<usize>) {}
}
