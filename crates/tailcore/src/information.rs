//! The training environments' information stage (issue 18; in the core since issue 28): what the
//! controller of one system among M sharing the uplink knows, slot by slot, for a batch of
//! environments of one plant stepped from outside (`tailwncs.rl.information`, `rl/env.py`).
//!
//! Per environment and slot k, the simulator's stages (slot.rs) for that one system:
//!
//! 1. `predict`: the predictor's (x_hat, Psi) from what the controller knew before the slot
//!    (predictor/, the simulator's own components);
//! 2. `receive`: in a slot of the system (round robin over M, which the caller decides, since it
//!    owns the draws) the fading (eq. 2), the power policy and its eligibility (eq. 3; an
//!    ineligible slot is lost) and the MMSE receiver (eq. 4-5); the AoI is 1 on a reception,
//!    else grows by 1 (eq. 6);
//! 3. the state used (x_tilde on a reception, else x_hat; with no predictor the last reception,
//!    and the controller applies u = 0) and the policy input (observation.rs).
//!
//! `step` then applies the actions, steps the plants (plant.rs) and lets each predictor learn the
//! finished slot before the next slot's stages: one call per batched step. Every draw comes from
//! outside, per environment (the plant noise; the fading and receiver normals only in a slot of
//! the system), so the environments keep their own generators' streams.

use crate::channel::{channel_from_normals, gram, mmse_cov_info, mmse_estimate, transmit_power};
use crate::config::{ChannelConfig, GprData, GprOptions, PlantKind, PredictorKind, MAX_ACTION_DIM};
use crate::draws::Draws;
use crate::error::{check_finite, Error, Result};
use crate::gpr::{GprHyper, Kernel, RefitBounds};
use crate::observation::{self, PolicyInput};
use crate::plant::{env_step, EnvBatch};
use crate::predictor::{
    ekf::EkfPredictor, gpr::GprPredictor, kalman::KalmanPredictor, none::NoPrediction,
    residual::ResidualGpr, Context, Model, Observation, Predictor, Scratch,
};
use crate::rng::Rng;
use nalgebra::{Cholesky, SMatrix, SVector};

/// The predictors the training environments run (ARIMA's per-slot series is the simulator's).
pub const TRAINING_PREDICTORS: &[PredictorKind] = &[
    PredictorKind::None,
    PredictorKind::Kalman,
    PredictorKind::Ekf,
    PredictorKind::Gpr,
    PredictorKind::GprResidual,
];

/// What the information stage of a batch reads and never writes.
#[derive(Debug, Clone)]
pub struct InfoSpec {
    pub d: usize,
    pub n: usize,
    /// The controller's model, row-major: A (D x D), B (D x N) and the plant noise W (D x D).
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub w: Vec<f64>,
    /// The plant, whose own map the `ekf` predictor rolls forward.
    pub plant: PlantKind,
    pub predictor: PredictorKind,
    /// The GPR predictors' kernel, fixed hyperparameters and window of receptions.
    pub gpr_kernel: Kernel,
    pub gpr_hyper: GprHyper,
    pub gpr_window: usize,
    pub input: PolicyInput,
    /// The uplink (its `channels` and `receiver` are not read: one channel, the MMSE receiver).
    pub channel: ChannelConfig,
    /// The system's mean channel power gain, 10^(-path_loss_db / 10) (1: the paper's channel):
    /// the fading normals are scaled by its square root, as the simulator's `channel::Fading`
    /// scales them (the fading stays i.i.d. from slot to slot here).
    pub gain: f64,
}

/// A slot's draws per environment: whether the slot is the system's and, if so, its fading then
/// receiver normals (`link_draws` per environment; the rows of the others are not read).
pub struct SlotDraws<'a> {
    pub scheduled: &'a [bool],
    pub link: &'a [f64],
}

/// What a slot gives per environment, one row each.
pub struct SlotOut<'a> {
    /// The policy input: the state used, then the features of the input (obs_dim per row).
    pub obs: &'a mut [f64],
    /// The AoI after the slot's reception.
    pub beta: &'a mut [f64],
    /// Whether the controller acts on the slot (false: no fresh state and no predictor).
    pub acts: &'a mut [bool],
    pub received: &'a mut [bool],
    /// The state used (D per row) and its covariance (D x D): V on a reception, else Psi.
    pub used: &'a mut [f64],
    pub cov: &'a mut [f64],
}

/// One environment's controller between calls.
struct EnvState<const D: usize, const N: usize> {
    predictor: Predictor<D, N>,
    k: usize,
    beta: f64,
    last_rx: SVector<f64, D>,
    psi: SMatrix<f64, D, D>,
    fresh: Option<(SVector<f64, D>, SMatrix<f64, D, D>)>,
    used: SVector<f64, D>,
}

/// The uplink of one system compiled for D: one channel, the MMSE receiver.
struct Link<const D: usize> {
    cfg: ChannelConfig,
    normals: usize,
    rows: usize,
    nv: f64,
    s_inv: SMatrix<f64, D, D>,
    s_prior: SMatrix<f64, D, D>,
    f: Vec<f64>,
    /// sqrt(gain), and the scaled fading normals of a slot when it is not 1.
    amp: f64,
    scaled: Vec<f64>,
}

impl<const D: usize> Link<D> {
    /// (x_tilde, V) of a transmission of `x` with the draws `z` (fading, then receiver normals),
    /// or None when the power policy finds the slot ineligible.
    fn receive(
        &mut self,
        x: &SVector<f64, D>,
        z: &[f64],
    ) -> Option<(SVector<f64, D>, SMatrix<f64, D, D>)> {
        let c = &self.cfg;
        let (mut fading, noise) = z.split_at(self.normals);
        if self.amp != 1.0 {
            // One multiply per normal, as `channel::Fading::apply`: the simulator's bits.
            let a = self.amp;
            self.scaled.clear();
            self.scaled.extend(fading.iter().map(|v| v * a));
            fading = &self.scaled;
        }
        let h2 = channel_from_normals(c.kind, D, fading, &c.omega_obs, &mut self.f);
        let (p, ok) = transmit_power(c.power, h2, c.gamma0, c.n0, c.bandwidth, c.p_max_mw);
        if !ok {
            return None;
        }
        let ftf = gram::<D>(&self.f, self.rows);
        let v = mmse_cov_info(&self.s_inv, &ftf, p, self.nv).unwrap_or(self.s_prior);
        Some((
            mmse_estimate(&self.f, self.rows, &v, x, noise, p, self.nv),
            v,
        ))
    }
}

/// The batch for state and action dimensions D, N.
struct Batch<const D: usize, const N: usize> {
    a: SMatrix<f64, D, D>,
    b: SMatrix<f64, D, N>,
    w: SMatrix<f64, D, D>,
    plant: PlantKind,
    kind: PredictorKind,
    gpr: GprOptions,
    input: PolicyInput,
    link: Link<D>,
    envs: Vec<Option<EnvState<D, N>>>,
    scratch: Scratch,
    /// Never drawn from: the training predictors use fixed hyperparameters (no refit restarts).
    draws: Draws<'static>,
    obs_buf: Vec<f64>,
}

/// The dimension-free face of `Batch`.
trait Stage: Send {
    /// Starts environment `i` from the known state `x0` at slot 0 and writes its row `r` of `out`.
    fn reset(
        &mut self,
        i: usize,
        x0: &[f64],
        scheduled: bool,
        link: &[f64],
        out: &mut SlotOut,
        r: usize,
    );
    /// Environment `i` learns its slot with the applied action `u`, then runs its next slot on
    /// the plant's next state `x` and writes row `i` of `out`.
    fn advance(
        &mut self,
        i: usize,
        u: &[f64],
        x: &[f64],
        scheduled: bool,
        link: &[f64],
        out: &mut SlotOut,
    );
}

impl<const D: usize, const N: usize> Batch<D, N> {
    fn new(spec: &InfoSpec, n_envs: usize) -> Result<Self> {
        let mat = |v: &[f64]| SMatrix::<f64, D, D>::from_row_slice(v);
        let s_prior = mat(&spec.channel.s_prior);
        crate::channel::check_symmetric("S", &s_prior)?;
        let s_inv = Cholesky::new(s_prior)
            .ok_or_else(|| Error::NotPositiveDefinite { param: "S".into() })?
            .inverse();
        let kind = spec.channel.kind;
        Ok(Batch {
            a: mat(&spec.a),
            b: SMatrix::<f64, D, N>::from_row_slice(&spec.b),
            w: mat(&spec.w),
            plant: spec.plant,
            kind: spec.predictor,
            gpr: GprOptions {
                kernel: spec.gpr_kernel,
                hyper: spec.gpr_hyper,
                data: GprData::Receptions,
                window: spec.gpr_window,
                lag: 0,
                refit: false,
                restarts: 0,
                // Read by the refit only.
                bounds: RefitBounds {
                    amp: (1.0, 1.0),
                    l: (1.0, 1.0),
                },
            },
            input: spec.input,
            link: Link {
                cfg: spec.channel.clone(),
                normals: kind.normals_per_draw(D),
                rows: kind.rows(D),
                nv: kind.noise_var(spec.channel.n0),
                s_inv,
                s_prior,
                f: vec![0.0; kind.rows(D) * D],
                amp: spec.gain.sqrt(),
                scaled: Vec::with_capacity(kind.normals_per_draw(D)),
            },
            envs: (0..n_envs).map(|_| None).collect(),
            scratch: Scratch::default(),
            draws: Draws::new(Rng::for_run(0, 0), None, 1, 1, 1),
            obs_buf: Vec::with_capacity(D + 2),
        })
    }

    /// The predictor of an episode from `x0` (the simulator's components, built with the
    /// options the training runs them with).
    fn predictor(&self, x0: SVector<f64, D>) -> Predictor<D, N> {
        let g = &self.gpr;
        match self.kind {
            PredictorKind::Kalman => Predictor::Kalman(KalmanPredictor::new(x0)),
            PredictorKind::Gpr => Predictor::Gpr(GprPredictor::new(*g)),
            PredictorKind::GprResidual => {
                Predictor::GprResidual(ResidualGpr::new(g.kernel, g.hyper, g.window, x0))
            }
            PredictorKind::Ekf => Predictor::Ekf(EkfPredictor::new(x0)),
            PredictorKind::None => Predictor::None(NoPrediction),
            PredictorKind::Arima => unreachable!("refused by InfoBatch::new"),
        }
    }

    /// Stages 1-3 of environment i's current slot on the plant state `x`; writes row `r`.
    fn slot(
        &mut self,
        i: usize,
        x: &[f64],
        scheduled: bool,
        link: &[f64],
        out: &mut SlotOut,
        r: usize,
    ) {
        let e = self.envs[i].as_mut().expect("reset before a slot");
        let mut ctx = Context {
            model: Model {
                a: &self.a,
                b: &self.b,
                w: &self.w,
                plant: self.plant,
            },
            m: 0,
            last_rx: e.last_rx,
            draws: &mut self.draws,
            scratch: &mut self.scratch,
        };
        let (x_hat, psi) = e.predictor.predict(e.k, &mut ctx);
        e.psi = psi;
        e.fresh = if scheduled {
            self.link
                .receive(&SVector::<f64, D>::from_column_slice(x), link)
        } else {
            None
        };
        e.beta = if e.fresh.is_some() { 1.0 } else { e.beta + 1.0 };
        let (used, cov, acts) = match e.fresh {
            Some((xt, v)) => (xt, v, true),
            None => (x_hat, psi, e.predictor.acts_without_reception()),
        };
        e.used = used;
        observation::fill(
            self.input,
            used.as_slice(),
            e.beta,
            cov.trace(),
            &mut self.obs_buf,
        );
        let w = self.obs_buf.len();
        out.obs[r * w..(r + 1) * w].copy_from_slice(&self.obs_buf);
        out.beta[r] = e.beta;
        out.acts[r] = acts;
        out.received[r] = e.fresh.is_some();
        out.used[r * D..(r + 1) * D].copy_from_slice(used.as_slice());
        out.cov[r * D * D..(r + 1) * D * D].copy_from_slice(cov.transpose().as_slice());
    }
}

impl<const D: usize, const N: usize> Stage for Batch<D, N> {
    fn reset(
        &mut self,
        i: usize,
        x0: &[f64],
        scheduled: bool,
        link: &[f64],
        out: &mut SlotOut,
        r: usize,
    ) {
        let x0v = SVector::<f64, D>::from_column_slice(x0);
        self.envs[i] = Some(EnvState {
            predictor: self.predictor(x0v),
            k: 0,
            beta: 1.0,
            last_rx: x0v,
            psi: SMatrix::zeros(),
            fresh: None,
            used: x0v,
        });
        self.slot(i, x0, scheduled, link, out, r);
    }

    fn advance(
        &mut self,
        i: usize,
        u: &[f64],
        x: &[f64],
        scheduled: bool,
        link: &[f64],
        out: &mut SlotOut,
    ) {
        let e = self.envs[i].as_mut().expect("reset before a step");
        let obs = Observation {
            k: e.k,
            fresh: e.fresh,
            used: e.used,
            u: SVector::<f64, N>::from_column_slice(u),
            psi: e.psi,
        };
        let model = Model {
            a: &self.a,
            b: &self.b,
            w: &self.w,
            plant: self.plant,
        };
        e.predictor.observe(&obs, &model);
        if let Some((xt, _)) = e.fresh {
            e.last_rx = xt;
        }
        e.k += 1;
        self.slot(i, x, scheduled, link, out, i);
    }
}

fn build<const D: usize, const N: usize>(spec: &InfoSpec, n_envs: usize) -> Result<Box<dyn Stage>> {
    Ok(Box::new(Batch::<D, N>::new(spec, n_envs)?))
}

/// The information stage of `n_envs` environments of one plant.
pub struct InfoBatch {
    stage: Box<dyn Stage>,
    d: usize,
    n: usize,
    obs_dim: usize,
    link_draws: usize,
    /// Per environment: started, and whether its controller acts on the current slot.
    started: Vec<bool>,
    acts: Vec<bool>,
    u_buf: Vec<f64>,
}

fn invalid(param: &str, expected: impl Into<String>, got: impl Into<String>) -> Error {
    Error::invalid(param, expected, got)
}

fn check_len(name: &str, got: usize, want: usize) -> Result<()> {
    if got != want {
        return Err(invalid(name, format!("{want} values"), format!("{got}")));
    }
    Ok(())
}

impl InfoBatch {
    pub fn new(spec: InfoSpec, n_envs: usize) -> Result<Self> {
        let (d, n) = (spec.d, spec.n);
        if n_envs == 0 {
            return Err(invalid("n_envs", "at least 1 environment", "0"));
        }
        if !TRAINING_PREDICTORS.contains(&spec.predictor) {
            let names: Vec<&str> = TRAINING_PREDICTORS.iter().map(|k| k.name()).collect();
            return Err(Error::unknown(
                "predictor",
                crate::error::one_of(&names),
                format!("{:?}", spec.predictor.name()),
            ));
        }
        for (name, got, want) in [
            ("A", spec.a.len(), d * d),
            ("B", spec.b.len(), d * n),
            ("W", spec.w.len(), d * d),
        ] {
            check_len(name, got, want)?;
        }
        check_finite("A", spec.a.iter().chain(&spec.b).chain(&spec.w))?;
        // `ekf` rolls the plant's own map, which exists at its (D, N) only.
        if let Some((pd, pn)) = spec.plant.dims() {
            if (d, n) != (pd, pn) {
                return Err(invalid(
                    "plant",
                    format!("D = {pd}, N = {pn} for {}", spec.plant.label()),
                    format!("D = {d}, N = {n}"),
                ));
            }
        }
        spec.plant.validate_params("")?;
        spec.channel.validate(d)?;
        if !(spec.gain.is_finite() && spec.gain > 0.0) {
            return Err(invalid(
                "gain",
                "a finite mean channel power gain > 0 (10^(-path_loss_db / 10))",
                format!("{}", spec.gain),
            ));
        }
        if matches!(
            spec.predictor,
            PredictorKind::Gpr | PredictorKind::GprResidual
        ) {
            spec.gpr_hyper.validate()?;
            if spec.gpr_window == 0 {
                return Err(invalid("gpr_window", "a window size >= 1", "0"));
            }
        }
        let stage = crate::dispatch_dims!(
            (d, n),
            build,
            Err(invalid(
                "state/action dimension",
                "1 <= D <= 4 and 1 <= N <= 2",
                format!("D = {d}, N = {n}")
            )),
            &spec,
            n_envs
        )?;
        Ok(InfoBatch {
            stage,
            d,
            n,
            obs_dim: d + spec.input.extra(),
            link_draws: spec.channel.kind.normals_per_draw(d) + spec.channel.kind.rows(d),
            started: vec![false; n_envs],
            acts: vec![false; n_envs],
            u_buf: vec![0.0; n_envs * n],
        })
    }

    pub fn n_envs(&self) -> usize {
        self.started.len()
    }

    /// Inputs per policy input row: D + the observation's features.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Normals of a slot of the system: the fading's, then the receiver's.
    pub fn link_draws(&self) -> usize {
        self.link_draws
    }

    fn check_out(&self, rows: usize, out: &SlotOut) -> Result<()> {
        let d = self.d;
        for (name, got, want) in [
            ("obs", out.obs.len(), rows * self.obs_dim),
            ("beta", out.beta.len(), rows),
            ("acts", out.acts.len(), rows),
            ("received", out.received.len(), rows),
            ("used", out.used.len(), rows * d),
            ("cov", out.cov.len(), rows * d * d),
        ] {
            check_len(name, got, want)?;
        }
        Ok(())
    }

    fn check_draws(&self, rows: usize, draws: &SlotDraws) -> Result<()> {
        check_len("scheduled", draws.scheduled.len(), rows)?;
        check_len("link", draws.link.len(), rows * self.link_draws)?;
        let l = self.link_draws;
        check_finite(
            "link",
            draws
                .link
                .chunks_exact(l.max(1))
                .zip(draws.scheduled)
                .filter(|(_, &s)| s)
                .flat_map(|(row, _)| row.iter()),
        )
    }

    /// Starts the episodes of environments `envs` from the known states `x0` (one row of D each)
    /// at slot 0; `draws` and `out` have one row per entry of `envs`, in its order.
    pub fn reset(
        &mut self,
        envs: &[usize],
        x0: &[f64],
        draws: SlotDraws,
        mut out: SlotOut,
    ) -> Result<()> {
        let (d, l, rows) = (self.d, self.link_draws, envs.len());
        check_len("x0", x0.len(), rows * d)?;
        check_finite("x0", x0.iter())?;
        self.check_draws(rows, &draws)?;
        self.check_out(rows, &out)?;
        if let Some(&i) = envs.iter().find(|&&i| i >= self.n_envs()) {
            return Err(invalid(
                "envs",
                format!("environment indices below {}", self.n_envs()),
                format!("{i}"),
            ));
        }
        for (r, &i) in envs.iter().enumerate() {
            self.stage.reset(
                i,
                &x0[r * d..(r + 1) * d],
                draws.scheduled[r],
                &draws.link[r * l..(r + 1) * l],
                &mut out,
                r,
            );
            self.started[i] = true;
            self.acts[i] = out.acts[r];
        }
        Ok(())
    }

    /// One step of every environment: the plants of `plant` step from `x` (E x D) with the
    /// actions `u` (E x N; 0 where the controller does not act, then clipped) and the plant
    /// noise `z` (E x D), writing `x_next` and the stage costs (stability, control) as
    /// `plant::env_step` does; then each predictor learns its slot and the next slot's stages run
    /// on `x_next` with `draws`, written to `out`.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        plant: &EnvBatch<'_>,
        x: &[f64],
        u: &[f64],
        z: &[f64],
        draws: SlotDraws,
        x_next: &mut [f64],
        costs: &mut [f64],
        mut out: SlotOut,
    ) -> Result<()> {
        let (d, n, e, l) = (self.d, self.n, self.n_envs(), self.link_draws);
        check_len("u", u.len(), e * n)?;
        check_len("x", x.len(), e * d)?;
        self.check_draws(e, &draws)?;
        self.check_out(e, &out)?;
        if self.started.iter().any(|s| !s) {
            return Err(invalid(
                "step",
                "reset() of every environment before a step",
                "a step",
            ));
        }
        check_finite("u", u.iter())?;
        // No fresh state and no predictor: the controller applies 0 (V1).
        for (i, (dst, src)) in self
            .u_buf
            .chunks_exact_mut(n)
            .zip(u.chunks_exact(n))
            .enumerate()
        {
            for (a, &b) in dst.iter_mut().zip(src) {
                *a = if self.acts[i] { b } else { 0.0 };
            }
        }
        env_step(plant, d, n, x, &self.u_buf, z, x_next, costs)?;
        for i in 0..e {
            // The applied action, as env_step clips it.
            let mut uc = [0.0; MAX_ACTION_DIM];
            for (c, v) in uc.iter_mut().zip(&self.u_buf[i * n..(i + 1) * n]) {
                *c = v.max(plant.u_min).min(plant.u_max);
            }
            self.stage.advance(
                i,
                &uc[..n],
                &x_next[i * d..(i + 1) * d],
                draws.scheduled[i],
                &draws.link[i * l..(i + 1) * l],
                &mut out,
            );
            self.acts[i] = out.acts[i];
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::channel::{ChannelKind, PowerPolicy};
    use crate::config::{ReceiverKind, TailKind};

    const A: [f64; 4] = [1.0075, 1.0, 0.0075, 1.0];
    const B: [f64; 2] = [1.0, 1.0];
    const W: [f64; 4] = [0.02, 0.0, 0.0, 0.02];
    const L: [f64; 4] = [0.1, 0.0, 0.0, 0.1];
    const EYE: [f64; 4] = [1.0, 0.0, 0.0, 1.0];

    fn spec(predictor: PredictorKind) -> InfoSpec {
        InfoSpec {
            d: 2,
            n: 1,
            a: A.to_vec(),
            b: B.to_vec(),
            w: W.to_vec(),
            plant: PlantKind::Linear,
            predictor,
            gpr_kernel: Kernel::Periodic,
            gpr_hyper: GprHyper {
                h: 0.8544,
                l: 0.3066,
                s: 59.12,
                noise: 0.01807,
            },
            gpr_window: 10,
            input: PolicyInput::StateAgeCov,
            channel: ChannelConfig {
                kind: ChannelKind::Complex,
                channels: 1,
                power: PowerPolicy::Fixed { p_mw: 660.0 },
                p_max_mw: 1000.0,
                n0: 1.0,
                bandwidth: 1.0,
                gamma0: 100.0,
                omega_obs: EYE.to_vec(),
                s_prior: EYE.to_vec(),
                receiver: ReceiverKind::Mmse,
                fading_rho: 0.0,
            },
            gain: 1.0,
        }
    }

    fn plant() -> EnvBatch<'static> {
        EnvBatch {
            plant: PlantKind::Linear,
            a: &A,
            b: &B,
            w_factor: &L,
            q: &EYE,
            y: &[0.1],
            eta: &[0.0, 0.0],
            tail: TailKind::Any,
            u_min: -10.0,
            u_max: 10.0,
        }
    }

    struct Out {
        obs: Vec<f64>,
        beta: Vec<f64>,
        acts: Vec<bool>,
        received: Vec<bool>,
        used: Vec<f64>,
        cov: Vec<f64>,
    }

    impl Out {
        fn new(rows: usize) -> Self {
            Out {
                obs: vec![0.0; rows * 4],
                beta: vec![0.0; rows],
                acts: vec![false; rows],
                received: vec![false; rows],
                used: vec![0.0; rows * 2],
                cov: vec![0.0; rows * 4],
            }
        }
        fn slot(&mut self) -> SlotOut<'_> {
            SlotOut {
                obs: &mut self.obs,
                beta: &mut self.beta,
                acts: &mut self.acts,
                received: &mut self.received,
                used: &mut self.used,
                cov: &mut self.cov,
            }
        }
    }

    /// Steps one environment never scheduled with action 20 (clipped to 10) and noise 0.
    fn unscheduled(kind: PredictorKind, steps: usize) -> (Out, Vec<f64>) {
        let mut batch = InfoBatch::new(spec(kind), 1).unwrap();
        let link = vec![0.0; batch.link_draws()];
        let idle = SlotDraws {
            scheduled: &[false],
            link: &link,
        };
        let mut out = Out::new(1);
        let x0 = [1.0, -0.5];
        batch.reset(&[0], &x0, idle, out.slot()).unwrap();
        let mut x = x0.to_vec();
        for _ in 0..steps {
            let (mut xn, mut costs) = (vec![0.0; 2], vec![0.0; 2]);
            let idle = SlotDraws {
                scheduled: &[false],
                link: &link,
            };
            batch
                .step(
                    &plant(),
                    &x,
                    &[20.0],
                    &[0.0, 0.0],
                    idle,
                    &mut xn,
                    &mut costs,
                    out.slot(),
                )
                .unwrap();
            x = xn;
        }
        (out, x)
    }

    #[test]
    fn without_receptions_the_age_grows_and_v1_applies_nothing() {
        let (out, x) = unscheduled(PredictorKind::None, 2);
        // x0 is known at slot 0 (beta 1 before it), then three slots without a reception.
        assert_eq!(out.beta, vec![4.0]);
        assert!(!out.acts[0] && !out.received[0]);
        // u = 0: x = A^2 x0; the controller still uses x0 with Psi = W.
        let a = SMatrix::<f64, 2, 2>::from_row_slice(&A);
        let want = a * (a * SVector::<f64, 2>::new(1.0, -0.5));
        assert_eq!(x, want.as_slice());
        assert_eq!(out.used, vec![1.0, -0.5]);
        assert_eq!(out.obs[2], 4f64.ln());
        assert_eq!(out.obs[3], 0.04f64.ln_1p());
    }

    #[test]
    fn the_model_rollout_uses_the_clipped_action() {
        let (out, x) = unscheduled(PredictorKind::Kalman, 1);
        assert!(out.acts[0]);
        // x_hat = A x0 + B clip(20): the plant's own step without noise.
        assert_eq!(out.used, x);
        assert_eq!(out.cov, W.to_vec());
    }

    #[test]
    fn a_step_before_every_reset_and_bad_draws_are_refused() {
        let mut batch = InfoBatch::new(spec(PredictorKind::Kalman), 2).unwrap();
        let link = vec![0.0; 2 * batch.link_draws()];
        let mut out = Out::new(2);
        let (mut xn, mut costs) = (vec![0.0; 4], vec![0.0; 4]);
        let draws = SlotDraws {
            scheduled: &[false, false],
            link: &link,
        };
        let err = batch
            .step(
                &plant(),
                &[0.0; 4],
                &[0.0; 2],
                &[0.0; 4],
                draws,
                &mut xn,
                &mut costs,
                out.slot(),
            )
            .unwrap_err();
        assert!(err.to_string().contains("reset"), "{err}");
        let nan = vec![f64::NAN; batch.link_draws()];
        let mut one = Out::new(1);
        let draws = SlotDraws {
            scheduled: &[true],
            link: &nan,
        };
        assert!(batch.reset(&[0], &[0.0, 0.0], draws, one.slot()).is_err());
        let arima = InfoBatch::new(spec(PredictorKind::Arima), 1);
        assert!(arima.is_err());
    }
}
