//! The whole-horizon WNCS simulator (Sections II-IV, Algorithm 1 step 2): runs x systems x K
//! slots in one call, runs in parallel with rayon, each run's randomness derived from
//! (seed, run index) only.
//!
//! Per slot k (the stages of slot.rs): every controller predicts its state (x_hat, Psi);
//! channels are drawn on each of the C sub-channels; schedulers that price a reception see the
//! loops' predictions, covariances, gains and values; the scheduler ranks sensors and at most C
//! of them transmit on distinct channels, each decoded by the MMSE receiver (success iff
//! gamma >= gamma_0); AoI, virtual queues and predictors are updated; each controller applies its
//! policy to the state it has; costs accumulate; the plants step.

use crate::config::{SchedulerKind, SimConfig};
use crate::error::{Error, Result};
pub use crate::output::{RunOutput, Trajectory};
use crate::prepared::Prepared;
use crate::scheduler::Scheduler;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

fn invalid(param: &str, expected: impl Into<String>, got: impl Into<String>) -> Error {
    Error::invalid(param, expected, got)
}

/// Runs the simulation: one `RunOutput` per run, in run order.
pub fn simulate(cfg: &SimConfig) -> Result<Vec<RunOutput>> {
    simulate_cancellable(cfg, &AtomicBool::new(false))
}

/// [`simulate`] that stops within 16 slots of every run once `cancel` is set,
/// returning `Error::Cancelled` (the bindings set it on Ctrl-C).
pub fn simulate_cancellable(cfg: &SimConfig, cancel: &AtomicBool) -> Result<Vec<RunOutput>> {
    cfg.validate()?;
    if cfg.scheduler.kind == SchedulerKind::External {
        return Err(invalid(
            "scheduler",
            "a scheduler of the core (external decisions are the scheduling environment's)",
            "external",
        ));
    }
    crate::dispatch_dims!(
        (cfg.d, cfg.n),
        run_all,
        unreachable!("validated dimensions"),
        cfg,
        cancel
    )
}

fn run_all<const D: usize, const N: usize>(
    cfg: &SimConfig,
    cancel: &AtomicBool,
) -> Result<Vec<RunOutput>> {
    let prep = Prepared::<D, N>::new(cfg, Scheduler::from_config(cfg).pricing())?;
    let run =
        |r| crate::slot::run_one::<D, N>(crate::slot::Borrowed { cfg, prep: &prep }, r, cancel);
    let (runs, threads) = (cfg.run.runs, cfg.run.threads);
    let outs = if threads == 1 || runs <= 1 {
        // No pool to build (it costs more than a short simulation): the runs one after another.
        (0..runs).map(run).collect()
    } else if threads == 0 {
        (0..runs).into_par_iter().map(run).collect()
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| invalid("threads", "a thread count the OS can start", e.to_string()))?;
        pool.install(|| (0..runs).into_par_iter().map(run).collect())
    };
    if cancel.load(Ordering::Relaxed) {
        return Err(Error::Cancelled);
    }
    Ok(outs)
}
