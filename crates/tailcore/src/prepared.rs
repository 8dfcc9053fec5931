//! What a run reads and never writes, compiled once per call from a validated configuration
//! (the checked runtime form): the per-system matrices as fixed-size nalgebra types, each
//! policy's offline gain, the receiver's prior, and the look-aheads of the schedulers that price a
//! reception. Also the online gain fit of eq. (12), which reads the offline gains.

use crate::config::{PlantKind, SimConfig};
use crate::error::{Error, Result};
use crate::lyapunov::fit_gain_normal;
use crate::predictor::Model;
use crate::scheduler::voi::Lookahead;
use nalgebra::{Cholesky, SMatrix, SVector};
use std::collections::VecDeque;

pub(crate) struct Prepared<const D: usize, const N: usize> {
    pub(crate) plant: Vec<PlantKind>,
    pub(crate) a: Vec<SMatrix<f64, D, D>>,
    pub(crate) b: Vec<SMatrix<f64, D, N>>,
    pub(crate) w: Vec<SMatrix<f64, D, D>>,
    pub(crate) wl: Vec<SMatrix<f64, D, D>>,
    pub(crate) q: Vec<SMatrix<f64, D, D>>,
    pub(crate) y: Vec<SMatrix<f64, N, N>>,
    /// The offline fit of each system's applied action (action_scale included).
    pub(crate) offline_gain: Vec<SMatrix<f64, N, D>>,
    pub(crate) s_inv: SMatrix<f64, D, D>,
    pub(crate) s_prior: SMatrix<f64, D, D>,
    /// A^h and N_h of each system for the value of information (empty unless a scheduler prices).
    pub(crate) lookahead: Vec<Lookahead<D>>,
}

impl<const D: usize, const N: usize> Prepared<D, N> {
    pub(crate) fn model(&self, m: usize) -> Model<'_, D, N> {
        Model {
            plant: self.plant[m],
            a: &self.a[m],
            b: &self.b[m],
            w: &self.w[m],
        }
    }
}

fn mat<const R: usize, const C: usize>(v: &[f64]) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_row_slice(v)
}

impl<const D: usize, const N: usize> Prepared<D, N> {
    /// The per-system matrices, the receiver's prior and, when the scheduler prices a reception
    /// over `pricing` = Some(H) slots, the look-aheads of a validated config.
    pub(crate) fn new(cfg: &SimConfig, pricing: Option<usize>) -> Result<Self> {
        let s_prior = mat::<D, D>(&cfg.channel.s_prior);
        crate::channel::check_symmetric("S", &s_prior)?;
        let s_inv = Cholesky::new(s_prior)
            .ok_or_else(|| Error::NotPositiveDefinite { param: "S".into() })?
            .inverse();
        let ctl = &cfg.control;
        let gains: Vec<SMatrix<f64, N, D>> = ctl
            .policies
            .iter()
            .map(|p| mat::<N, D>(&p.offline_gain(D, N, ctl.u_min, ctl.u_max)) * ctl.action_scale)
            .collect();
        Ok(Prepared::<D, N> {
            plant: cfg.systems.iter().map(|s| s.plant).collect(),
            a: cfg.systems.iter().map(|s| mat(&s.a)).collect(),
            b: cfg.systems.iter().map(|s| mat(&s.b)).collect(),
            w: cfg.systems.iter().map(|s| mat(&s.w)).collect(),
            wl: cfg.systems.iter().map(|s| mat(&s.w_factor)).collect(),
            q: cfg.systems.iter().map(|s| mat(&s.q)).collect(),
            y: cfg.systems.iter().map(|s| mat(&s.y)).collect(),
            offline_gain: cfg.systems.iter().map(|s| gains[s.policy]).collect(),
            s_inv,
            s_prior,
            lookahead: match pricing {
                Some(h) => cfg
                    .systems
                    .iter()
                    .map(|s| Lookahead::new(&mat(&s.a), &mat(&s.w), h))
                    .collect(),
                None => Vec::new(),
            },
        })
    }
}

/// Phi of eq. (12) from the last `window` (used state, action) pairs, or the policy's offline fit.
pub(crate) fn current_gain<const D: usize, const N: usize>(
    prep: &Prepared<D, N>,
    gains: &VecDeque<(SVector<f64, D>, SVector<f64, N>)>,
    m: usize,
    window: usize,
    fallbacks: &mut u64,
) -> SMatrix<f64, N, D> {
    if gains.len() < window {
        return prep.offline_gain[m];
    }
    let mut xtx = SMatrix::<f64, D, D>::zeros();
    let mut xtu = SMatrix::<f64, D, N>::zeros();
    for (x, u) in gains {
        xtx += x * x.transpose();
        xtu += x * u.transpose();
    }
    match fit_gain_normal(&xtx, &xtu) {
        Some(phi) => phi,
        None => {
            *fallbacks += 1;
            prep.offline_gain[m]
        }
    }
}
