//! GPR prediction of missing states (eq. 16-18, 23-24): a zero-mean GP per state dimension over
//! slot indices, on the controller's last receptions (paper) or on the last entries of its own
//! per-slot series of used states (the authors' scripts), with fixed hyperparameters or refit by
//! bounded maximum likelihood whenever the training window changes. Psi = diag(latent variance).

use super::{Context, Model, Observation, Predict, PredictionOut};
use crate::config::SimConfig;
use crate::draws::Source;
use crate::gpr::{gpr_fit_ml_unchecked, GprFactor, GprHyper, Kernel, FIXED_WINDOW};
use nalgebra::{Const, Dyn, SMatrix, SVector};
use std::collections::VecDeque;

pub use crate::config::{GprData, GprOptions, GprTarget};

/// A factored posterior (also the residual GPR's): the fixed-size padded factor for small windows,
/// a dynamic one beyond.
pub(super) enum Factor<const C: usize> {
    Fixed(Box<GprFactor<Const<FIXED_WINDOW>, Const<C>>>),
    Dynamic(Box<GprFactor<Dyn, Const<C>>>),
}

impl<const C: usize> Factor<C> {
    pub(super) fn build(
        t: &[f64],
        y: impl Fn(usize, usize) -> f64,
        hyper: GprHyper,
        kernel: Kernel,
    ) -> Option<Self> {
        if t.len() <= FIXED_WINDOW {
            GprFactor::with_kernel(Const::<FIXED_WINDOW>, Const::<C>, t, y, hyper, kernel)
                .ok()
                .map(|f| Factor::Fixed(Box::new(f)))
        } else {
            GprFactor::with_kernel(Dyn(t.len()), Const::<C>, t, y, hyper, kernel)
                .ok()
                .map(|f| Factor::Dynamic(Box::new(f)))
        }
    }

    pub(super) fn predict_into(&self, tq: f64, mean: &mut [f64]) -> f64 {
        match self {
            Factor::Fixed(f) => f.predict_into(tq, mean),
            Factor::Dynamic(f) => f.predict_into(tq, mean),
        }
    }
}

/// The posterior the predictions come from.
enum Posterior<const D: usize> {
    Empty,
    /// Fixed hyperparameters: one factor shared by the dimensions (the kernel depends on times only).
    Shared(Factor<D>),
    /// Refit hyperparameters: one factor per dimension.
    PerDim(Vec<Factor<1>>),
}

pub struct GprPredictor<const D: usize> {
    opts: GprOptions,
    /// Training entries (slot, state), oldest first: receptions, or the per-slot series.
    entries: VecDeque<(f64, SVector<f64, D>)>,
    posterior: Posterior<D>,
    /// The entries changed since the posterior was built.
    stale: bool,
}

impl<const D: usize> GprPredictor<D> {
    pub fn new(opts: GprOptions) -> Self {
        GprPredictor {
            opts,
            entries: VecDeque::new(),
            posterior: Posterior::Empty,
            stale: false,
        }
    }

    fn capacity(&self) -> usize {
        match self.opts.data {
            GprData::Receptions => self.opts.window,
            GprData::Series => self.opts.window + self.opts.lag,
        }
    }

    /// The training set: every entry but the newest `lag` of the series.
    fn training(&self) -> usize {
        match self.opts.data {
            GprData::Receptions => self.entries.len(),
            GprData::Series => self.entries.len().saturating_sub(self.opts.lag),
        }
    }

    fn rebuild<const N: usize>(&mut self, k: usize, ctx: &mut Context<'_, '_, D, N>) {
        let n = self.training();
        if n == 0 {
            self.posterior = Posterior::Empty;
            return;
        }
        let sc = &mut *ctx.scratch;
        sc.t.clear();
        sc.t.extend(self.entries.iter().take(n).map(|(t, _)| *t));
        let entries = &self.entries;
        let o = self.opts;
        if !o.refit {
            self.posterior = Factor::build(&sc.t, |i, d| entries[i].1[d], o.hyper, o.kernel)
                .map_or(Posterior::Empty, Posterior::Shared);
            return;
        }
        sc.restarts.resize(o.restart_draws(D), 0.0);
        ctx.draws.fill(Source::Restarts, k, ctx.m, &mut sc.restarts);
        let (lo, hi) = o.bounds.log_box();
        let mut factors = Vec::with_capacity(D);
        for d in 0..D {
            sc.y.clear();
            sc.y.extend(entries.iter().take(n).map(|(_, x)| x[d]));
            let starts: Vec<[f64; 2]> = (0..o.restarts)
                .map(|r| {
                    let u = &sc.restarts[(d * o.restarts + r) * 2..(d * o.restarts + r) * 2 + 2];
                    [
                        lo[0] + u[0] * (hi[0] - lo[0]),
                        lo[1] + u[1] * (hi[1] - lo[1]),
                    ]
                })
                .collect();
            let (hyper, _) =
                gpr_fit_ml_unchecked(&sc.t, &sc.y, o.kernel, o.hyper, o.bounds, &starts);
            let y = &sc.y;
            match Factor::<1>::build(&sc.t, |i, _| y[i], hyper, o.kernel) {
                Some(f) => factors.push(f),
                None => {
                    self.posterior = Posterior::Empty;
                    return;
                }
            }
        }
        self.posterior = Posterior::PerDim(factors);
    }
}

impl<const D: usize, const N: usize> Predict<D, N> for GprPredictor<D> {
    fn from_config(cfg: &SimConfig, _x0: SVector<f64, D>) -> Self {
        GprPredictor::new(cfg.predictor.gpr)
    }

    fn predict(&mut self, k: usize, ctx: &mut Context<'_, '_, D, N>) -> PredictionOut<D> {
        // The kernel matrix changes only with the training window: factor (and refit) once per
        // change, i.e. once per reception on receptions, every slot on the series.
        if self.stale {
            self.rebuild(k, ctx);
            self.stale = false;
        }
        let tq = k as f64;
        match &self.posterior {
            Posterior::Empty => (ctx.last_rx, *ctx.model.w),
            Posterior::Shared(f) => {
                let mut mean = [0.0; D];
                let var = f.predict_into(tq, &mut mean);
                (
                    SVector::<f64, D>::from_column_slice(&mean),
                    SMatrix::<f64, D, D>::identity() * var,
                )
            }
            Posterior::PerDim(fs) => {
                let mut xh = SVector::<f64, D>::zeros();
                let mut psi = SMatrix::<f64, D, D>::zeros();
                for (d, f) in fs.iter().enumerate() {
                    let mut mean = [0.0];
                    psi[(d, d)] = f.predict_into(tq, &mut mean);
                    xh[d] = mean[0];
                }
                (xh, psi)
            }
        }
    }

    fn observe(&mut self, obs: &Observation<D, N>, _model: &Model<'_, D, N>) {
        let entry = match (self.opts.data, obs.fresh) {
            (GprData::Receptions, Some((xt, _))) => (obs.k as f64, xt),
            (GprData::Receptions, None) => return,
            (GprData::Series, _) => (obs.k as f64, obs.used),
        };
        if self.entries.len() == self.capacity() {
            self.entries.pop_front();
        }
        self.entries.push_back(entry);
        self.stale = true;
    }
}
