//! One run of the WNCS slot loop, as a short sequence of stages over a run state (the staged
//! step of rapier's `PhysicsPipeline::step`). Per slot k after the warm-up:
//!
//! 1. `predict`: every controller's prediction (x_hat, Psi) of its state;
//! 2. `channels`: each system's fading on each of the C sub-channels, its power and eligibility;
//! 3. `price`: G_l(c) (eq. 21) and the loops' values, only for the schedulers that use them;
//! 4. `schedule`: the scheduler ranks systems; `assign` gives the first ones distinct channels;
//! 5. `receive`: each transmission is decoded by the MMSE receiver (success iff eligible), the
//!    AoI updated and the scheduler told the outcome;
//! 6. `control`: each controller acts on what it has, costs accrue, predictors learn, plants step.
//!
//! Draws are consumed in this order, system by system, so a run depends on (seed, run index)
//! only; with C = 1 every stage does what the single-channel loop did, bit for bit.

use crate::channel::{
    channel_from_normals, channel_power, gram, mmse_cov_info, mmse_estimate, receive_as_published,
    transmit_power, ChannelKind, Fading,
};
use crate::config::{ReceiverKind, SimConfig, AGE_BINS};
use crate::cost::stage_cost;
use crate::draws::{Draws, InjectedRef, Source};
use crate::lyapunov::{dlyap_fixed, g_l, upsilon_gamma};
use crate::observation;
use crate::output::{RunOutput, Trajectory};
use crate::plant::step_plant;
use crate::policy::Policy;
use crate::predictor::{
    arima::{predict_batch, ArimaPredictor, BatchScratch},
    Context, Observation, Predictor, Scratch,
};
use crate::prepared::{current_gain, Prepared};
use crate::rng::Rng;
use crate::scheduler::{
    top_by,
    voi::{value as voi_value, VoiScratch, Weights},
    Loops, Outcome, Scheduler, SlotView,
};
use nalgebra::{SMatrix, SVector};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// What a run reads and never writes: its config and what was prepared from it, borrowed by a
/// whole-horizon call, shared by an environment stepped from outside (sched_env.rs).
pub(crate) trait Shared<const D: usize, const N: usize>: Clone {
    fn cfg(&self) -> &SimConfig;
    fn prep(&self) -> &Prepared<D, N>;
}

#[derive(Clone, Copy)]
pub(crate) struct Borrowed<'c, const D: usize, const N: usize> {
    pub(crate) cfg: &'c SimConfig,
    pub(crate) prep: &'c Prepared<D, N>,
}

impl<const D: usize, const N: usize> Shared<D, N> for Borrowed<'_, D, N> {
    fn cfg(&self) -> &SimConfig {
        self.cfg
    }
    fn prep(&self) -> &Prepared<D, N> {
        self.prep
    }
}

impl<const D: usize, const N: usize> Shared<D, N> for Arc<(SimConfig, Prepared<D, N>)> {
    fn cfg(&self) -> &SimConfig {
        &self.0
    }
    fn prep(&self) -> &Prepared<D, N> {
        &self.1
    }
}

/// Run-index bit that marks the shadow predictors' stream.
const SHADOW_STREAM: u64 = 1 << 63;

/// Slots between two looks at the cancellation flag.
const CANCEL_CHECK_SLOTS: usize = 16;

/// One plant and its controller during a run.
struct SysState<const D: usize, const N: usize> {
    x: SVector<f64, D>,
    last_rx: SVector<f64, D>,
    beta: f64,
    predictor: Predictor<D, N>,
    /// The shadow predictors and their prediction of the current slot.
    shadows: Vec<(Predictor<D, N>, SVector<f64, D>, SMatrix<f64, D, D>)>,
    /// (used state, applied action) pairs of the online gain fit, eq. (12).
    gains: VecDeque<(SVector<f64, D>, SVector<f64, N>)>,
    stab: f64,
    ctrl: f64,
    aoi: f64,
    pow: f64,
}

/// Per-slot buffers of the uplink: C sub-channels per system, row-major over (system, channel).
struct Uplink<const D: usize> {
    c: usize,
    rows: usize,
    nv: f64,
    /// The fading model and the observation matrix Omega (row-major, D x D) F is formed with.
    kind: ChannelKind,
    omega_obs: Vec<f64>,
    /// The slot's fading of each (system, channel) j = m C + ch, `per_draw` normals each.
    zs: Vec<f64>,
    /// F of each (system, channel), rows x D, and F^T F: formed from `zs` only where the slot
    /// reads them (`Uplink::form`), since most systems neither transmit nor are priced.
    fs: Vec<f64>,
    ftf: Vec<SMatrix<f64, D, D>>,
    formed: Vec<bool>,
    p_tx: Vec<f64>,
    elig: Vec<bool>,
    /// Per system, its best channel: the eligible one of least power (ties to the lowest
    /// index), else the one of least power; with its power, p/P_max and eligibility.
    best: Vec<usize>,
    p_best: Vec<f64>,
    p_hat: Vec<f64>,
    elig_any: Vec<bool>,
    /// Per system, ||H||_F^2 on its best channel over its mean g D^2 (the opportunistic rule's
    /// weight).
    rel_gain: Vec<f64>,
    rxbuf: Vec<f64>,
    fading: Fading,
}

impl<const D: usize> Uplink<D> {
    /// Normals one draw of a channel consumes.
    fn per_draw(&self) -> usize {
        self.kind.normals_per_draw(D)
    }

    /// F and F^T F of (system, channel) j from its normals of this slot, formed on first use.
    fn form(&mut self, j: usize) {
        if self.formed[j] {
            return;
        }
        let (nh, rows) = (self.per_draw(), self.rows);
        let f = &mut self.fs[j * rows * D..(j + 1) * rows * D];
        channel_from_normals(
            self.kind,
            D,
            &self.zs[j * nh..(j + 1) * nh],
            &self.omega_obs,
            f,
        );
        self.ftf[j] = gram::<D>(f, rows);
        self.formed[j] = true;
    }
}

/// The scheduler's view of slot k: the uplink's state, the AoIs, the bounds and the priced loops.
fn slot_view<'a, const D: usize>(
    k: usize,
    up: &'a Uplink<D>,
    betas: &'a [f64],
    gl: &'a [f64],
    loops: Option<&'a Loops>,
) -> SlotView<'a> {
    SlotView {
        k,
        channels: up.c,
        beta: betas,
        p_hat: &up.p_hat,
        eligible: &up.elig_any,
        rel_gain: &up.rel_gain,
        bound: gl,
        loops,
    }
}

/// The slot's schedule: the ranked candidates, the (system, channel) pairs that transmit, and
/// per system what it sent and whether it was received.
struct Schedule<const D: usize> {
    ranked: Vec<usize>,
    age_ranked: Vec<usize>,
    assigned: Vec<(usize, usize)>,
    free: Vec<bool>,
    sent: Vec<bool>,
    p_sent: Vec<f64>,
    rx: Vec<Option<(SVector<f64, D>, SMatrix<f64, D, D>)>>,
    received: Vec<bool>,
    /// Per channel: the system on it (-1: none) and whether it was received.
    on_channel: Vec<i64>,
    ok_channel: Vec<bool>,
}

#[derive(Default)]
struct Counters {
    z_fallbacks: u64,
    gain_fallbacks: u64,
    transmissions: u64,
    successes: u64,
    differs: u64,
}

/// Everything one run carries from slot to slot.
pub(crate) struct RunState<'d, const D: usize, const N: usize, S: Shared<D, N>> {
    ctx: S,
    draws: Draws<'d>,
    shadow_draws: Draws<'d>,
    scheduler: Scheduler,
    blind: bool,
    priced: bool,
    needs_bound: bool,
    st: Vec<SysState<D, N>>,
    traj: Option<Trajectory>,
    up: Uplink<D>,
    sch: Schedule<D>,
    x_hat: Vec<SVector<f64, D>>,
    psi: Vec<SMatrix<f64, D, D>>,
    gl: Vec<f64>,
    betas: Vec<f64>,
    loops: Loops,
    voi_scratch: VoiScratch,
    last_cost: Vec<(f64, f64)>,
    n: Counters,
    pred_err_sq: Vec<f64>,
    pred_err_n: Vec<u64>,
    shadow_err_sq: Vec<f64>,
    shadow_err_n: Vec<u64>,
    // Scratch of the predictors and the policies.
    scratch: Scratch,
    arima_batch: bool,
    arima_scratch: BatchScratch,
    last_rx_buf: Vec<SVector<f64, D>>,
    pred_out: Vec<(SVector<f64, D>, SMatrix<f64, D, D>)>,
    wz: [f64; D],
    ubuf: [f64; N],
    pz: [f64; N],
    mlp_buf: (Vec<f64>, Vec<f64>),
    obs_buf: Vec<f64>,
    act: ActBatch<N>,
}

/// The policy input of a system acting on `used` with its age `beta`: `observation::fill` with
/// the covariance of what it acts on (its reception's V, else its prediction's Psi).
fn fill_input<const D: usize>(
    policy: &Policy,
    used: &SVector<f64, D>,
    beta: f64,
    fresh: &Option<(SVector<f64, D>, SMatrix<f64, D, D>)>,
    psi: &SMatrix<f64, D, D>,
    buf: &mut Vec<f64>,
) {
    let cov_trace = match fresh {
        Some((_, v)) => v.trace(),
        None => psi.trace(),
    };
    observation::fill(policy.input(), used.as_slice(), beta, cov_trace, buf);
}

/// The act stage's batch (stage 6a): every system's action before the rest of stage 6, the
/// systems of one MLP policy through one batched forward pass (`Mlp::forward_batch`, the same
/// bits as one system at a time). Only when no policy draws from the run's stream (the Gaussian
/// one does, between the systems' plant draws, whose order batching would move).
struct ActBatch<const N: usize> {
    on: bool,
    u: Vec<SVector<f64, N>>,
    /// Per policy: the inputs of its systems this slot (row-major) and which systems they are.
    rows: Vec<Vec<f64>>,
    sys: Vec<Vec<usize>>,
    out: Vec<f64>,
    buf: (Vec<f64>, Vec<f64>),
}

pub(crate) fn run_one<const D: usize, const N: usize>(
    ctx: Borrowed<'_, D, N>,
    r: usize,
    cancel: &AtomicBool,
) -> RunOutput {
    let cfg = ctx.cfg;
    let mut run = RunState::new(
        ctx,
        cfg.run.injected.as_ref().map(InjectedRef::Borrowed),
        r,
        Scheduler::from_config(cfg),
    );
    let mut diverged = None;
    for k in 0..cfg.run.horizon {
        // The result is discarded when cancelled: stop this run at once.
        if k % CANCEL_CHECK_SLOTS == 0 && cancel.load(Ordering::Relaxed) {
            break;
        }
        if let Some(at) = run.slot(k) {
            diverged = Some(at);
            break;
        }
    }
    run.finish(diverged)
}

impl<'d, const D: usize, const N: usize, S: Shared<D, N>> RunState<'d, D, N, S> {
    /// Run r (within the call, global index run_offset + r) of `ctx`'s config, its draws from
    /// `injected` (run r of it) when given, else from the run's own stream.
    pub(crate) fn new(
        ctx: S,
        injected: Option<InjectedRef<'d>>,
        r: usize,
        mut scheduler: Scheduler,
    ) -> Self {
        let shared = ctx.clone();
        let cfg = shared.cfg();
        let mm = cfg.systems.len();
        let kk = cfg.run.horizon;
        let c = cfg.channel.channels;
        let run_index = cfg.run.run_offset + r as u64;
        let draws = Draws::new(
            Rng::for_run(cfg.run.seed, run_index),
            injected.clone().map(|i| (i, r)),
            mm,
            kk,
            c,
        );
        // The shadows' restarts come from a stream of their own, so watching never moves the
        // loop's draws (injected draws are indexed by slot and system: the same for both).
        let shadow_draws = Draws::new(
            Rng::for_run(cfg.run.seed, run_index ^ SHADOW_STREAM),
            injected.map(|i| (i, r)),
            mm,
            kk,
            c,
        );
        let traj = cfg
            .run
            .trajectory_runs
            .contains(&run_index)
            .then(|| Trajectory {
                x: Vec::with_capacity(kk * mm * D),
                u: Vec::with_capacity(kk * mm * N),
                x_used: Vec::with_capacity(kk * mm * D),
                aoi: Vec::with_capacity(kk * mm),
                power: Vec::with_capacity(kk * mm),
                scheduled: Vec::with_capacity(kk * c),
                success: Vec::with_capacity(kk * c),
            });
        let priced = scheduler.pricing().is_some();
        let loops = if priced {
            Loops {
                d: D,
                n: N,
                x_hat: vec![0.0; mm * D],
                psi: vec![0.0; mm * D * D],
                v: vec![0.0; mm * D * D],
                gain: vec![0.0; mm * N * D],
                q: cfg
                    .systems
                    .iter()
                    .flat_map(|s| s.q.iter().copied())
                    .collect(),
                y: cfg
                    .systems
                    .iter()
                    .flat_map(|s| s.y.iter().copied())
                    .collect(),
                value: vec![0.0; mm],
            }
        } else {
            Loops::default()
        };
        let st: Vec<SysState<D, N>> = cfg
            .systems
            .iter()
            .map(|s| {
                let x0 = SVector::<f64, D>::from_column_slice(&s.x0);
                SysState {
                    x: x0,
                    last_rx: x0,
                    beta: 1.0,
                    predictor: Predictor::from_config(cfg, cfg.predictor.kind, x0),
                    shadows: cfg
                        .predictor
                        .shadows
                        .iter()
                        .map(|&w| (Predictor::from_config(cfg, w, x0), x0, SMatrix::zeros()))
                        .collect(),
                    gains: VecDeque::new(),
                    stab: 0.0,
                    ctrl: 0.0,
                    aoi: 0.0,
                    pow: 0.0,
                }
            })
            .collect();
        let arima_batch = st
            .iter()
            .all(|s| matches!(&s.predictor, Predictor::Arima(p) if p.batches()));
        let rows = cfg.channel.kind.rows(D);
        RunState {
            ctx,
            draws,
            shadow_draws,
            blind: scheduler.blind(),
            needs_bound: scheduler.needs_bound(),
            scheduler,
            priced,
            st,
            traj,
            up: Uplink {
                c,
                rows,
                nv: cfg.channel.kind.noise_var(cfg.channel.n0),
                kind: cfg.channel.kind,
                omega_obs: cfg.channel.omega_obs.clone(),
                zs: vec![0.0; mm * c * cfg.channel.kind.normals_per_draw(D)],
                fs: vec![0.0; mm * c * rows * D],
                ftf: vec![SMatrix::zeros(); mm * c],
                formed: vec![false; mm * c],
                p_tx: vec![0.0; mm * c],
                elig: vec![false; mm * c],
                best: vec![0; mm],
                p_best: vec![0.0; mm],
                p_hat: vec![0.0; mm],
                elig_any: vec![false; mm],
                rel_gain: vec![0.0; mm],
                rxbuf: vec![0.0; rows],
                fading: Fading::new(
                    cfg.channel.fading_rho,
                    &cfg.systems.iter().map(|s| s.gain).collect::<Vec<_>>(),
                    c * cfg.channel.kind.normals_per_draw(D),
                ),
            },
            sch: Schedule {
                ranked: Vec::with_capacity(mm),
                age_ranked: Vec::with_capacity(mm),
                assigned: Vec::with_capacity(c),
                free: vec![true; c],
                sent: vec![false; mm],
                p_sent: vec![0.0; mm],
                rx: vec![None; mm],
                received: vec![false; mm],
                on_channel: vec![-1; c],
                ok_channel: vec![false; c],
            },
            x_hat: vec![SVector::zeros(); mm],
            psi: vec![SMatrix::zeros(); mm],
            gl: vec![0.0; mm],
            betas: vec![0.0; mm],
            loops,
            voi_scratch: VoiScratch::default(),
            last_cost: vec![(0.0, 0.0); mm],
            n: Counters::default(),
            pred_err_sq: vec![0.0; AGE_BINS],
            pred_err_n: vec![0; AGE_BINS],
            shadow_err_sq: vec![0.0; AGE_BINS * cfg.predictor.shadows.len()],
            shadow_err_n: vec![0; AGE_BINS * cfg.predictor.shadows.len()],
            scratch: Scratch::default(),
            arima_batch,
            arima_scratch: BatchScratch::default(),
            last_rx_buf: vec![SVector::zeros(); mm],
            pred_out: vec![(SVector::zeros(), SMatrix::zeros()); mm],
            wz: [0.0; D],
            ubuf: [0.0; N],
            pz: [0.0; N],
            mlp_buf: (Vec::new(), Vec::new()),
            obs_buf: Vec::with_capacity(D + 2),
            act: ActBatch {
                on: !cfg.control.policies.iter().any(|p| p.is_stochastic()),
                u: vec![SVector::zeros(); mm],
                rows: vec![Vec::new(); cfg.control.policies.len()],
                sys: vec![Vec::new(); cfg.control.policies.len()],
                out: Vec::new(),
                buf: (Vec::new(), Vec::new()),
            },
        }
    }

    /// One slot; returns (slot, system) if a plant left the divergence bound.
    fn slot(&mut self, k: usize) -> Option<(usize, usize)> {
        if self.observe(k) {
            self.rank(k);
        }
        self.act(k)
    }

    /// Stages 1-3 of slot k: what the base station knows before deciding. False in the warm-up,
    /// where nobody transmits.
    pub(crate) fn observe(&mut self, k: usize) -> bool {
        self.sch.clear();
        if k < self.ctx.cfg().run.warmup_slots {
            return false;
        }
        self.predict(k);
        self.channels(k);
        self.price();
        true
    }

    /// What the scheduler sees at slot k (after `observe`).
    pub(crate) fn view(&self, k: usize) -> SlotView<'_> {
        slot_view(
            k,
            &self.up,
            &self.betas,
            &self.gl,
            self.priced.then_some(&self.loops),
        )
    }

    /// Stage 4a: the scheduler's ranking.
    fn rank(&mut self, k: usize) {
        let loops = self.priced.then_some(&self.loops);
        let view = slot_view(k, &self.up, &self.betas, &self.gl, loops);
        let draws = &mut self.draws;
        let mut i = 0;
        self.scheduler.choose(
            &view,
            &mut || {
                i += 1;
                draws.uniform(k, i - 1)
            },
            &mut self.sch.ranked,
        );
    }

    /// The ranking of slot k written from outside (the scheduling environment): systems below M,
    /// each once, best first.
    pub(crate) fn set_ranking(&mut self, ranked: impl Iterator<Item = usize>) {
        let mm = self.st.len();
        self.sch.ranked.clear();
        for m in ranked {
            if m < mm && !self.sch.ranked.contains(&m) {
                self.sch.ranked.push(m);
            }
        }
    }

    /// Stages 4b-6 of slot k (after `observe` and a ranking): assignment, reception, control.
    pub(crate) fn act(&mut self, k: usize) -> Option<(usize, usize)> {
        let warmup = k < self.ctx.cfg().run.warmup_slots;
        if !warmup {
            self.assign();
            self.receive(k);
        }
        if let Some(t) = self.traj.as_mut() {
            t.scheduled.extend_from_slice(&self.sch.on_channel);
            t.success.extend_from_slice(&self.sch.ok_channel);
        }
        self.control(k, warmup)
    }

    /// Systems, and the slot's (stability, control) cost of each (0 for the systems a diverging
    /// slot did not reach).
    pub(crate) fn last_costs(&self) -> &[(f64, f64)] {
        &self.last_cost
    }

    /// Per channel: the system on it (-1: none) and whether it was received.
    pub(crate) fn channel_use(&self) -> (&[i64], &[bool]) {
        (&self.sch.on_channel, &self.sch.ok_channel)
    }

    /// Stage 1: predictions for every controller (what it knows before this slot's reception),
    /// and their error by the age of the information. ARIMA's M x D fits are independent and run
    /// lane-parallel (same numbers).
    fn predict(&mut self, k: usize) {
        let mm = self.st.len();
        if self.arima_batch {
            for (buf, s) in self.last_rx_buf.iter_mut().zip(&self.st) {
                *buf = s.last_rx;
            }
            let mut preds: Vec<&mut ArimaPredictor<D>> = self
                .st
                .iter_mut()
                .filter_map(|s| match &mut s.predictor {
                    Predictor::Arima(p) => Some(p),
                    _ => None,
                })
                .collect();
            predict_batch(
                k,
                &mut preds,
                &self.last_rx_buf,
                &self.ctx.prep().w,
                &mut self.arima_scratch,
                &mut self.pred_out,
            );
            for m in 0..mm {
                (self.x_hat[m], self.psi[m]) = self.pred_out[m];
            }
        }
        for m in 0..mm {
            let s = &mut self.st[m];
            if !self.arima_batch {
                let mut ctx = Context {
                    model: self.ctx.prep().model(m),
                    m,
                    last_rx: s.last_rx,
                    draws: &mut self.draws,
                    scratch: &mut self.scratch,
                };
                (self.x_hat[m], self.psi[m]) = s.predictor.predict(k, &mut ctx);
            }
            let bin = (s.beta as usize).clamp(1, AGE_BINS) - 1;
            self.pred_err_sq[bin] += (self.x_hat[m] - s.x).norm_squared();
            self.pred_err_n[bin] += 1;
            for (i, (shadow, xh, psi)) in s.shadows.iter_mut().enumerate() {
                let mut ctx = Context {
                    model: self.ctx.prep().model(m),
                    m,
                    last_rx: s.last_rx,
                    draws: &mut self.shadow_draws,
                    scratch: &mut self.scratch,
                };
                (*xh, *psi) = shadow.predict(k, &mut ctx);
                self.shadow_err_sq[i * AGE_BINS + bin] += (*xh - s.x).norm_squared();
                self.shadow_err_n[i * AGE_BINS + bin] += 1;
            }
        }
    }

    /// Stage 2: every system's fading on each sub-channel, its power and eligibility there, and
    /// its best channel.
    fn channels(&mut self, k: usize) {
        let ctx = self.ctx.clone();
        let cfg = ctx.cfg();
        let up = &mut self.up;
        let (c, nh) = (up.c, up.per_draw());
        for m in 0..self.st.len() {
            let z = &mut up.zs[m * c * nh..(m + 1) * c * nh];
            self.draws.fill(Source::Channel, k, m, z);
            up.fading.apply(m, z);
            let mut best: Option<(usize, f64, bool, f64)> = None;
            for ch in 0..c {
                let j = m * c + ch;
                up.formed[j] = false;
                let h2 = channel_power(up.kind, D, &up.zs[j * nh..(j + 1) * nh]);
                let (p, ok) = transmit_power(
                    cfg.channel.power,
                    h2,
                    cfg.channel.gamma0,
                    cfg.channel.n0,
                    cfg.channel.bandwidth,
                    cfg.channel.p_max_mw,
                );
                up.p_tx[j] = p;
                up.elig[j] = ok;
                let better = match best {
                    None => true,
                    Some((_, bp, bok, _)) => (ok && !bok) || (ok == bok && p < bp),
                };
                if better {
                    best = Some((ch, p, ok, h2));
                }
            }
            let (ch, p, ok, h2) = best.unwrap_or((0, 0.0, false, 0.0));
            up.rel_gain[m] = h2 / (cfg.systems[m].gain * (D * D) as f64);
            up.best[m] = ch;
            up.p_best[m] = p;
            up.p_hat[m] = p / cfg.channel.p_max_mw;
            up.elig_any[m] = ok;
            self.betas[m] = self.st[m].beta;
        }
    }

    /// The covariance V the MMSE receiver leaves for system m on channel j = m C + ch at power p
    /// (V = S when nothing is sent).
    fn v_rx(&mut self, j: usize, p: f64) -> SMatrix<f64, D, D> {
        self.up.form(j);
        let prep = self.ctx.prep();
        mmse_cov_info(&prep.s_inv, &self.up.ftf[j], p, self.up.nv).unwrap_or(prep.s_prior)
    }

    /// Stage 3: what the pricing schedulers see, each system on its best channel: the stability
    /// bound G_l(c) of eq. (21), and the loops' predictions, gains and values (voi.rs).
    fn price(&mut self) {
        let ctx = self.ctx.clone();
        let (cfg, prep) = (ctx.cfg(), ctx.prep());
        if !(self.needs_bound || self.priced) {
            return;
        }
        let mm = self.st.len();
        // Proposed.py / LQR.py: one gain (the last system's) for every system.
        let shared_phi = cfg.scheduler.last_system_bound.then(|| {
            current_gain(
                prep,
                &self.st[mm - 1].gains,
                mm - 1,
                cfg.control.gain_window,
                &mut self.n.gain_fallbacks,
            )
        });
        for m in 0..mm {
            let phi = match shared_phi {
                Some(phi) => phi,
                None => current_gain(
                    prep,
                    &self.st[m].gains,
                    m,
                    cfg.control.gain_window,
                    &mut self.n.gain_fallbacks,
                ),
            };
            let j = m * self.up.c + self.up.best[m];
            let p = self.up.p_best[m];
            if self.needs_bound && (shared_phi.is_none() || m == mm - 1) {
                let ac = prep.a[m] - prep.b[m] * phi;
                let z = match dlyap_fixed(&ac, &SMatrix::<f64, D, D>::identity()) {
                    Some(z) => z,
                    None => {
                        self.n.z_fallbacks += 1;
                        SMatrix::identity()
                    }
                };
                let v = self.v_rx(j, p);
                let (ups, gam) = upsilon_gamma(
                    &prep.a[m],
                    &prep.b[m],
                    &phi,
                    &z,
                    &self.x_hat[m],
                    &self.psi[m],
                    &v,
                    &prep.w[m],
                    cfg.scheduler.zeta,
                );
                self.gl[m] = g_l(ups, gam);
            }
            if self.priced {
                let v = if p > 0.0 {
                    self.v_rx(j, p)
                } else {
                    prep.s_prior
                };
                let wts = Weights {
                    q: &prep.q[m],
                    y: &prep.y[m],
                    eta: &cfg.systems[m].eta,
                };
                let l = &mut self.loops;
                l.value[m] = voi_value(
                    &prep.lookahead[m],
                    &prep.a[m],
                    &prep.b[m],
                    &phi,
                    &wts,
                    &self.x_hat[m],
                    &self.psi[m],
                    &v,
                    &mut self.voi_scratch,
                );
                l.x_hat[m * D..(m + 1) * D].copy_from_slice(self.x_hat[m].as_slice());
                for i in 0..D {
                    for jj in 0..D {
                        l.psi[(m * D + i) * D + jj] = self.psi[m][(i, jj)];
                        l.v[(m * D + i) * D + jj] = v[(i, jj)];
                    }
                }
                for i in 0..N {
                    for jj in 0..D {
                        l.gain[(m * N + i) * D + jj] = phi[(i, jj)];
                    }
                }
            }
        }
        if self.needs_bound && shared_phi.is_some() {
            // `m_u_sup` is read after the loop: every queue is fed the last system's bound.
            let last = self.gl[mm - 1];
            self.gl.iter_mut().for_each(|g| *g = last);
        }
    }

    /// Stage 4b: the assignment gives each of the first ranked systems a free channel: the free
    /// one it can use with least power; a blind rule's pick with none takes the lowest free
    /// channel (and fails), another rule's is passed over.
    fn assign(&mut self) {
        let (up, sch) = (&self.up, &mut self.sch);
        for &m in &sch.ranked {
            if sch.assigned.len() == up.c {
                break;
            }
            let mut pick: Option<usize> = None;
            for ch in 0..up.c {
                let j = m * up.c + ch;
                if sch.free[ch]
                    && up.elig[j]
                    && pick.is_none_or(|b| up.p_tx[j] < up.p_tx[m * up.c + b])
                {
                    pick = Some(ch);
                }
            }
            if pick.is_none() && self.blind {
                pick = sch.free.iter().position(|&f| f);
            }
            if let Some(ch) = pick {
                sch.free[ch] = false;
                sch.assigned.push((m, ch));
            }
        }
        // The same slot under max-age: does this rule send another set of systems?
        top_by(
            &self.betas,
            &up.elig_any,
            up.c.min(self.betas.len()),
            &mut sch.age_ranked,
            |a, b| a > b,
        );
        let same = sch.assigned.len() == sch.age_ranked.len()
            && sch.assigned.iter().all(|(m, _)| sch.age_ranked.contains(m));
        if !same {
            self.n.differs += 1;
        }
    }

    /// Stage 5: transmissions in system order, MMSE decoding, AoI, and the scheduler's update.
    fn receive(&mut self, k: usize) {
        let ctx = self.ctx.clone();
        let (up, sch, prep) = (&mut self.up, &mut self.sch, ctx.prep());
        sch.assigned.sort_unstable();
        for &(m, ch) in &sch.assigned {
            let j = m * up.c + ch;
            let p = up.p_tx[j];
            self.n.transmissions += 1;
            sch.sent[m] = true;
            sch.p_sent[m] = p / ctx.cfg().channel.p_max_mw;
            sch.on_channel[ch] = m as i64;
            if !up.elig[j] {
                continue;
            }
            self.n.successes += 1;
            up.form(j);
            let v = mmse_cov_info(&prep.s_inv, &up.ftf[j], p, up.nv).unwrap_or(prep.s_prior);
            self.draws.fill(Source::Receiver, k, m, &mut up.rxbuf);
            let f = &up.fs[j * up.rows * D..(j + 1) * up.rows * D];
            let x = self.st[m].x;
            let mmse = mmse_estimate(f, up.rows, &v, &x, &up.rxbuf, p, up.nv);
            let xt = match ctx.cfg().channel.receiver {
                ReceiverKind::Mmse => mmse,
                // A singular system (probability zero) falls back to the MMSE estimate.
                ReceiverKind::AsPublished => receive_as_published(
                    f,
                    &prep.s_prior,
                    p,
                    ctx.cfg().channel.n0,
                    &x,
                    &up.rxbuf[..D],
                )
                .unwrap_or(mmse),
            };
            sch.rx[m] = Some((xt, v));
            sch.received[m] = true;
            sch.ok_channel[ch] = true;
        }
        for (m, s) in self.st.iter_mut().enumerate() {
            s.beta = if sch.received[m] { 1.0 } else { s.beta + 1.0 };
            self.betas[m] = s.beta;
        }
        self.scheduler.update(&Outcome {
            sent: &sch.sent,
            p_sent: &sch.p_sent,
            received: &sch.received,
            beta: &self.betas,
            p_hat: &up.p_hat,
            bound: &self.gl,
        });
    }

    /// What system m acts on this slot: its reception (in the warm-up its exact state, known
    /// without error), else its prediction if its predictor acts without receptions, else its
    /// last reception, unapplied: (fresh, used, applied).
    #[allow(clippy::type_complexity)]
    fn acting(
        &self,
        m: usize,
        warmup: bool,
    ) -> (
        Option<(SVector<f64, D>, SMatrix<f64, D, D>)>,
        SVector<f64, D>,
        bool,
    ) {
        let s = &self.st[m];
        let fresh = if warmup {
            Some((s.x, SMatrix::<f64, D, D>::zeros()))
        } else {
            self.sch.rx[m]
        };
        let (used, applied) = match &fresh {
            Some((xt, _)) => (*xt, true),
            None if s.predictor.acts_without_reception() => (self.x_hat[m], true),
            None => (s.last_rx, false),
        };
        (fresh, used, applied)
    }

    /// Stage 6a (with `ActBatch::on`): every acting system's action of this slot, the systems of
    /// each MLP policy in one batched forward pass; the others as stage 6 computes them. Each
    /// action is the one stage 6 would compute for its system, bit for bit.
    fn actions(&mut self, warmup: bool) {
        let ctx = self.ctx.clone();
        let cfg = ctx.cfg();
        let (u_min, u_max, scale) = (
            cfg.control.u_min,
            cfg.control.u_max,
            cfg.control.action_scale,
        );
        self.act.rows.iter_mut().for_each(Vec::clear);
        self.act.sys.iter_mut().for_each(Vec::clear);
        for m in 0..self.st.len() {
            let (fresh, used, applied) = self.acting(m, warmup);
            if !applied {
                continue;
            }
            let spec = &cfg.systems[m];
            let policy = &cfg.control.policies[spec.policy];
            fill_input(
                policy,
                &used,
                self.st[m].beta,
                &fresh,
                &self.psi[m],
                &mut self.obs_buf,
            );
            let act = &mut self.act;
            if let Policy::Mlp(_) = policy {
                act.rows[spec.policy].extend_from_slice(&self.obs_buf);
                act.sys[spec.policy].push(m);
            } else {
                policy.sample(
                    &self.obs_buf,
                    &self.pz,
                    u_min,
                    u_max,
                    &mut self.ubuf,
                    &mut self.mlp_buf,
                );
                act.u[m] = SVector::<f64, N>::from_column_slice(&self.ubuf) * scale;
            }
        }
        let act = &mut self.act;
        for (p, policy) in cfg.control.policies.iter().enumerate() {
            let Policy::Mlp(net) = policy else { continue };
            let rows = act.sys[p].len();
            if rows == 0 {
                continue;
            }
            act.out.clear();
            act.out.resize(rows * N, 0.0);
            net.forward_batch(&act.rows[p], rows, &mut act.out, &mut act.buf);
            for (&m, u) in act.sys[p].iter().zip(act.out.chunks_exact(N)) {
                // `Policy::action`'s clip, then the action scale, as stage 6.
                let clipped = SVector::<f64, N>::from_fn(|j, _| u[j].max(u_min).min(u_max));
                act.u[m] = clipped * scale;
            }
        }
    }

    /// Stage 6: control, costs, predictor updates, plant step.
    fn control(&mut self, k: usize, warmup: bool) -> Option<(usize, usize)> {
        self.last_cost.iter_mut().for_each(|c| *c = (0.0, 0.0));
        let ctx = self.ctx.clone();
        let (cfg, prep) = (ctx.cfg(), ctx.prep());
        if self.act.on {
            self.actions(warmup);
        }
        for m in 0..self.st.len() {
            let (fresh, used, applied) = self.acting(m, warmup);
            let spec = &cfg.systems[m];
            let policy = &cfg.control.policies[spec.policy];
            let mut u = SVector::<f64, N>::zeros();
            if applied && self.act.on {
                u = self.act.u[m];
            } else if applied {
                if policy.is_stochastic() {
                    self.draws.fill(Source::Policy, k, m, &mut self.pz);
                }
                fill_input(
                    policy,
                    &used,
                    self.st[m].beta,
                    &fresh,
                    &self.psi[m],
                    &mut self.obs_buf,
                );
                policy.sample(
                    &self.obs_buf,
                    &self.pz,
                    cfg.control.u_min,
                    cfg.control.u_max,
                    &mut self.ubuf,
                    &mut self.mlp_buf,
                );
                u = SVector::<f64, N>::from_column_slice(&self.ubuf) * cfg.control.action_scale;
            }
            let s = &mut self.st[m];
            let x = s.x;
            let (stab, ctrl) = stage_cost(&x, &u, &prep.q[m], &prep.y[m], &spec.eta, spec.tail);
            self.last_cost[m] = (stab, ctrl);
            s.stab += stab;
            s.ctrl += ctrl;
            s.aoi += s.beta;
            let p_sent = self.sch.p_sent[m];
            if self.sch.sent[m] {
                s.pow += p_sent;
            }
            if let Some(t) = self.traj.as_mut() {
                t.x.extend_from_slice(x.as_slice());
                t.u.extend_from_slice(u.as_slice());
                t.x_used.extend_from_slice(used.as_slice());
                t.aoi.push(s.beta);
                t.power.push(p_sent);
            }
            if applied {
                if s.gains.len() == cfg.control.gain_window {
                    s.gains.pop_front();
                }
                s.gains.push_back((used, u));
            }
            if let Some((xt, _)) = fresh {
                s.last_rx = xt;
            }
            let obs = Observation {
                k,
                fresh,
                used,
                u,
                psi: if warmup {
                    SMatrix::zeros()
                } else {
                    self.psi[m]
                },
            };
            s.predictor.observe(&obs, &prep.model(m));
            for (shadow, xh, psi) in s.shadows.iter_mut() {
                // The loop's reception and action; the shadow's own prediction in between.
                let own = Observation {
                    used: fresh.map_or(*xh, |(xt, _)| xt),
                    psi: if warmup { SMatrix::zeros() } else { *psi },
                    ..obs
                };
                shadow.observe(&own, &prep.model(m));
            }
            // Plant step.
            for zi in self.wz.iter_mut() {
                *zi = 0.0;
            }
            self.draws.fill(Source::Plant, k, m, &mut self.wz);
            let w = prep.wl[m] * SVector::<f64, D>::from_column_slice(&self.wz);
            s.x = step_plant(spec.plant, &prep.a[m], &prep.b[m], &x, &u, &w);
            if s.x
                .iter()
                .any(|v| !v.is_finite() || v.abs() > cfg.run.divergence_bound)
            {
                return Some((k, m));
            }
        }
        None
    }

    /// The run's time averages (NaN when it diverged) and counters.
    fn finish(mut self, diverged: Option<(usize, usize)>) -> RunOutput {
        let (mm, c) = (self.st.len(), self.up.c);
        if let (Some((kd, _)), Some(t)) = (diverged, self.traj.as_mut()) {
            // Keep whole slots only: the diverged slot was recorded for some systems.
            t.x.truncate(kd * mm * D);
            t.u.truncate(kd * mm * N);
            t.x_used.truncate(kd * mm * D);
            t.aoi.truncate(kd * mm);
            t.power.truncate(kd * mm);
            t.scheduled.truncate(kd * c);
            t.success.truncate(kd * c);
        }
        let ctx = self.ctx.clone();
        let cfg = ctx.cfg();
        let nan = || vec![f64::NAN; mm];
        let mut out = RunOutput {
            stability: nan(),
            control: nan(),
            aoi: nan(),
            power: nan(),
            comm: nan(),
            diverged_slot: diverged.map_or(-1, |(k, _)| k as i64),
            diverged_system: diverged.map_or(-1, |(_, m)| m as i64),
            z_fallbacks: self.n.z_fallbacks,
            gain_fallbacks: self.n.gain_fallbacks,
            transmissions: self.n.transmissions,
            successes: self.n.successes,
            ca_differs: self.n.differs,
            pred_err_sq: self.pred_err_sq,
            pred_err_n: self.pred_err_n,
            shadow_err_sq: self.shadow_err_sq,
            shadow_err_n: self.shadow_err_n,
            trajectory: self.traj,
        };
        if diverged.is_none() {
            let kf = cfg.run.horizon as f64;
            for (m, s) in self.st.iter().enumerate() {
                out.stability[m] = s.stab / kf;
                out.control[m] = s.ctrl / kf;
                out.aoi[m] = s.aoi / kf;
                out.power[m] = s.pow / kf;
                out.comm[m] = cfg.comm.psi_beta * (1.0 + out.aoi[m]).ln()
                    + cfg.comm.psi_p * (1.0 + out.power[m]).ln();
            }
        }
        out
    }
}

impl<const D: usize> Schedule<D> {
    fn clear(&mut self) {
        self.ranked.clear();
        self.age_ranked.clear();
        self.assigned.clear();
        self.free.iter_mut().for_each(|f| *f = true);
        self.sent.iter_mut().for_each(|f| *f = false);
        self.p_sent.iter_mut().for_each(|p| *p = 0.0);
        self.rx.iter_mut().for_each(|r| *r = None);
        self.received.iter_mut().for_each(|f| *f = false);
        self.on_channel.iter_mut().for_each(|c| *c = -1);
        self.ok_channel.iter_mut().for_each(|f| *f = false);
    }
}
