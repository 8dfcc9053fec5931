//! ARIMA(p, d, q) per state dimension (variants V2, V3), fitted by conditional sum of squares to
//! the last `window` entries of the controller's per-slot series of used states, one slot ahead,
//! warm-started from the previous slot's fit; Psi = diag(SSE / (n - p)).
//!
//! With `ArimaData::AsPublished` the data are those of the authors' `RRARIMATail.py` (docs/model.md
//! decision 26): the zero-padded whole row before slot `PUBLISHED_SWITCH`, then the stale-dimension,
//! reversed window whose newest entry is 0.

use super::{Context, Model, Observation, Predict, PredictionOut};
use crate::arima::{
    arima_fit_forecast_batch, arima_fit_forecast_ws, pass_fast_order, ArimaOrder, BatchWorkspace,
    Fitted,
};
use crate::config::{ArimaData, SimConfig};
use nalgebra::{SMatrix, SVector};
use std::collections::VecDeque;

/// The slot from which `RRARIMATail.py` fits its 50-entry window instead of the whole row.
pub const PUBLISHED_SWITCH: usize = 55;

pub struct ArimaPredictor<const D: usize> {
    order: ArimaOrder,
    window: usize,
    data: ArimaData,
    /// K: the published row has K + 1 entries.
    horizon: usize,
    /// Entries kept per dimension.
    keep: usize,
    series: Vec<VecDeque<f64>>,
    params: Vec<Option<Vec<f64>>>,
    sigma2: SVector<f64, D>,
}

impl<const D: usize> ArimaPredictor<D> {
    pub fn new(order: ArimaOrder, window: usize, data: ArimaData, horizon: usize) -> Self {
        let keep = match data {
            ArimaData::Series => window,
            ArimaData::AsPublished => PUBLISHED_SWITCH.max(window),
        };
        ArimaPredictor {
            order,
            window,
            data,
            horizon,
            keep,
            series: vec![VecDeque::new(); D],
            params: vec![None; D],
            sigma2: SVector::zeros(),
        }
    }

    /// Whether slot k has data to fit.
    fn fits(&self) -> bool {
        match self.data {
            ArimaData::Series => self.series[0].len() >= self.order.min_points(),
            ArimaData::AsPublished => !self.series[0].is_empty(),
        }
    }

    /// Appends the data dimension d is fitted to at slot k.
    fn fill_data(&self, k: usize, d: usize, out: &mut Vec<f64>) {
        match self.data {
            ArimaData::Series => out.extend(self.series[d].iter().copied()),
            ArimaData::AsPublished if k < PUBLISHED_SWITCH => {
                // The row systems_schedule[d, m, n, :]: slots 0..k-1 filled, k..K still 0.
                let s = &self.series[d];
                let filled = s.len().min(k);
                out.extend(s.iter().skip(s.len() - filled).copied());
                out.extend(std::iter::repeat_n(0.0, self.horizon + 1 - filled));
            }
            ArimaData::AsPublished => {
                // dataset[count] = systems_schedule[j, m, n, k - count], j = D - 1 left over.
                let s = &self.series[D - 1];
                out.push(0.0);
                out.extend(s.iter().rev().take(self.window - 1).copied());
            }
        }
    }
}

impl<const D: usize> ArimaPredictor<D> {
    /// Whether `predict_batch` fits this predictor's order lane-parallel.
    pub fn batches(&self) -> bool {
        pass_fast_order(self.order)
    }

    /// Takes dimension d's fit (or its fallback) and returns the prediction of that dimension.
    fn take_fit(&mut self, d: usize, f: f64, sigma2: f64, params: &[f64], w_dd: f64) -> f64 {
        if f.is_finite() && sigma2.is_finite() {
            self.sigma2[d] = sigma2;
            match &mut self.params[d] {
                Some(v) => {
                    v.clear();
                    v.extend_from_slice(params);
                }
                slot => *slot = Some(params.to_vec()),
            }
            f
        } else {
            // Hold the last value and start the next fit afresh.
            self.sigma2[d] = w_dd;
            self.params[d] = None;
            *self.series[d].back().expect("non-empty series")
        }
    }

    /// The prediction without a fit: the last used state once there is one, else `last_rx`.
    fn hold(&self, last_rx: SVector<f64, D>) -> SVector<f64, D> {
        let mut xh = last_rx;
        if !self.series[0].is_empty() {
            for d in 0..D {
                xh[d] = *self.series[d].back().expect("series grow together");
            }
        }
        xh
    }
}

/// Buffers of `predict_batch`, reused from slot to slot.
#[derive(Default)]
pub struct BatchScratch {
    flat: Vec<f64>,
    /// (system, dimension, start in `flat`) of each fit.
    items: Vec<(usize, usize, usize)>,
    /// The end in `flat` of each fit's data.
    ends: Vec<usize>,
    ws: BatchWorkspace,
    out: Vec<Fitted>,
}

/// `predict` of every system's ARIMA predictor in one go (`preds[m]` with `last_rx[m]` and
/// `w[m]`), its M x D fits run lane-parallel by `arima_fit_forecast_batch`: the same numbers as
/// calling `predict` system by system.
pub fn predict_batch<const D: usize>(
    k: usize,
    preds: &mut [&mut ArimaPredictor<D>],
    last_rx: &[SVector<f64, D>],
    w: &[SMatrix<f64, D, D>],
    scratch: &mut BatchScratch,
    out: &mut [PredictionOut<D>],
) {
    scratch.flat.clear();
    scratch.items.clear();
    scratch.ends.clear();
    for (m, p) in preds.iter().enumerate() {
        if p.fits() {
            for d in 0..D {
                scratch.items.push((m, d, scratch.flat.len()));
                p.fill_data(k, d, &mut scratch.flat);
                scratch.ends.push(scratch.flat.len());
            }
        }
    }
    {
        let ys: Vec<&[f64]> = scratch
            .items
            .iter()
            .zip(&scratch.ends)
            .map(|(&(_, _, start), &end)| &scratch.flat[start..end])
            .collect();
        let inits: Vec<Option<&[f64]>> = scratch
            .items
            .iter()
            .map(|&(m, d, _)| preds[m].params[d].as_deref())
            .collect();
        if let Some(p) = preds.first() {
            arima_fit_forecast_batch(&ys, p.order, &inits, &mut scratch.ws, &mut scratch.out);
        }
    }
    for (m, p) in preds.iter_mut().enumerate() {
        out[m] = (p.hold(last_rx[m]), w[m]);
    }
    for (&(m, d, _), fit) in scratch.items.iter().zip(&scratch.out) {
        let p = &mut preds[m];
        let np = p.order.n_params();
        out[m].0[d] = p.take_fit(d, fit.forecast, fit.sigma2, &fit.params[..np], w[m][(d, d)]);
        if d == D - 1 {
            out[m].1 = SMatrix::<f64, D, D>::from_diagonal(&p.sigma2);
        }
    }
}

impl<const D: usize, const N: usize> Predict<D, N> for ArimaPredictor<D> {
    fn from_config(cfg: &SimConfig, _x0: SVector<f64, D>) -> Self {
        let a = &cfg.predictor.arima;
        ArimaPredictor::new(a.order, a.window, a.data, cfg.run.horizon)
    }

    fn predict(&mut self, k: usize, ctx: &mut Context<'_, '_, D, N>) -> PredictionOut<D> {
        let w = ctx.model.w;
        if self.fits() {
            let mut xh = ctx.last_rx;
            for d in 0..D {
                let buf = &mut ctx.scratch.series;
                buf.clear();
                self.fill_data(k, d, buf);
                let (params, sigma2, f) = arima_fit_forecast_ws(
                    buf,
                    self.order,
                    self.params[d].as_deref(),
                    &mut ctx.scratch.arima,
                );
                xh[d] = self.take_fit(d, f, sigma2, &params, w[(d, d)]);
            }
            return (xh, SMatrix::<f64, D, D>::from_diagonal(&self.sigma2));
        }
        (self.hold(ctx.last_rx), *w)
    }

    fn observe(&mut self, obs: &Observation<D, N>, _model: &Model<'_, D, N>) {
        for d in 0..D {
            if self.series[d].len() == self.keep {
                self.series[d].pop_front();
            }
            self.series[d].push_back(obs.used[d]);
        }
    }
}
