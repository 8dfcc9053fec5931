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

use crate::arima::ArimaOrder;
use crate::channel::{ChannelKind, PowerPolicy};
pub use crate::draws::Injected;
use crate::error::{check_finite, check_positive, Error, Result};
use crate::lyapunov::fit_gain_normal;
use crate::policy::Policy;
use crate::predictor::gpr::GprOptions;
use crate::predictor::Model;
use crate::scheduler::voi::Lookahead;
use nalgebra::{Cholesky, SMatrix, SVector};
use rayon::prelude::*;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlantKind {
    /// x' = A x + B u + w (eq. 1).
    Linear,
    /// Mountain car in deviation coordinates x = [delta, v] (DESIGN.md):
    /// v' = v + u + alpha sin(b delta) + w_2, delta' = delta + v' + w_1.
    MountainCar { alpha: f64, b: f64 },
}

/// The tail indicator f of the stability cost x^T Q x f (eq. 7-8).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TailKind {
    /// f = 1{any |x_d| > eta_d} (DESIGN.md).
    Any,
    /// f = 1{|x_0| > eta_0}: the position only (the authors' RL reward).
    Position,
    /// The authors' `cal_cost` (D = 2): f = 0 only when |x_0| <= eta_0 and the velocity lies in
    /// the band of width eta_1 pointing back to the origin (x_0 < 0 and 0 <= x_1 <= eta_1, or
    /// x_0 >= 0 and -eta_1 <= x_1 <= 0); f = 1 otherwise.
    Directional,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SchedulerKind {
    RoundRobin,
    ControlAware,
    MaxAge,
    Random,
    Voi,
    Whittle,
    Dpp,
    /// The scorer network of `SimConfig::scorer` (scheduler/learned.rs).
    Learned,
    /// Rankings written by the scheduling environment (sched_env.rs), never by `simulate`.
    External,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PredictorKind {
    None,
    Arima,
    Gpr,
    Kalman,
}

/// A predictor with its GP target: the controllers' (`predictor`, `gpr.target`) or a shadow's
/// (`SimConfig::shadow_predictors`: it predicts every slot and learns from the loop's receptions
/// and applied actions, and its own predictions in between, but no controller acts on it, so its
/// error measures the predictor on the loop's data).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PredictorChoice {
    pub kind: PredictorKind,
    /// The residual GP (`gpr_target = residual`) when `kind` is `Gpr`.
    pub residual: bool,
}

/// What the ARIMA predictor fits (docs/model.md decision 26).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArimaData {
    /// The last `arima_window` entries of the controller's own per-slot series.
    Series,
    /// `RRARIMATail.py` / `RRARIMALQR.py` as published: before slot 55 each dimension's whole
    /// row of K + 1 entries (the series so far, zeros for the slots not yet simulated); from slot
    /// 55 one window for every dimension, the last dimension's entries k, k-1, ..., k-49 (a stale
    /// loop index), newest first, the first of them (slot k, not yet filled) 0.
    AsPublished,
}

/// The state estimate of a reception (docs/model.md decision 26).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReceiverKind {
    /// The MMSE receiver of eq. (4)-(5) in real-composite form, noise variance N0/2 per real
    /// dimension.
    Mmse,
    /// The authors' scripts: x = Re(sqrt(p) S H^T (p H S H^T + N0 I)^-1 y) with the transpose
    /// where the conjugate transpose belongs, y = sqrt(p) H x + n and n real with standard
    /// deviation N0/2 (`normal(0, Noise_var_u / 2)` takes a standard deviation).
    AsPublished,
}

/// One control system of the fleet. Matrices are row-major.
#[derive(Debug, Clone)]
pub struct SystemSpec {
    pub plant: PlantKind,
    /// D x D; for the mountain car its Jacobian at the equilibrium (used by predictors and bounds).
    pub a: Vec<f64>,
    /// D x N.
    pub b: Vec<f64>,
    /// Plant-noise covariance W, D x D.
    pub w: Vec<f64>,
    /// A factor L with L L^T = W (D x D), so that w = L z for standard normal z.
    pub w_factor: Vec<f64>,
    pub q: Vec<f64>,
    /// Control weight Y, N x N.
    pub y: Vec<f64>,
    /// Tail thresholds eta (D); all zeros gives the classic LQR cost.
    pub eta: Vec<f64>,
    pub tail: TailKind,
    pub x0: Vec<f64>,
    /// Index into `SimConfig::policies`.
    pub policy: usize,
}

#[derive(Debug, Clone)]
pub struct SimConfig {
    pub d: usize,
    pub n: usize,
    pub systems: Vec<SystemSpec>,
    pub policies: Vec<Policy>,
    pub channel: ChannelKind,
    /// Orthogonal sub-channels C of the uplink, each with its own fading per system: at most C
    /// systems transmit per slot (C = 1: the paper's uplink).
    pub channels: usize,
    pub power: PowerPolicy,
    pub p_max_mw: f64,
    /// Receiver noise power N0 (the plant noise is each system's W).
    pub n0: f64,
    pub bandwidth: f64,
    /// Linear SNR threshold gamma_0.
    pub gamma0: f64,
    /// Observation matrix Omega, D x D.
    pub omega_obs: Vec<f64>,
    /// Prior covariance S of the MMSE receiver, D x D.
    pub s_prior: Vec<f64>,
    pub scheduler: SchedulerKind,
    /// The network of the `Learned` scheduler.
    pub scorer: Option<crate::scheduler::learned::Scorer>,
    pub predictor: PredictorKind,
    pub gpr: GprOptions,
    pub arima_order: ArimaOrder,
    pub arima_window: usize,
    pub arima_data: ArimaData,
    pub receiver: ReceiverKind,
    /// Every system's stability bound G_l (and, for the schedulers that price a reception, its
    /// gain) is the last system's, as `Proposed.py` and `LQR.py` compute it (`m_u_sup` and the
    /// gain read after their system loops).
    pub last_system_bound: bool,
    /// Predictors that watch the loop without acting (equal-data prediction error).
    pub shadow_predictors: Vec<PredictorChoice>,
    pub gain_window: usize,
    pub v: f64,
    /// Look-ahead H (slots) of the value of information (`voi`, `dpp`).
    pub voi_horizon: usize,
    /// Time-average AoI budget per system and power budget of `dpp`.
    pub dpp_aoi_budget: f64,
    pub dpp_power_budget: f64,
    pub psi_beta: f64,
    pub psi_p: f64,
    pub zeta: f64,
    pub u_min: f64,
    pub u_max: f64,
    /// The applied action is action_scale x clip(policy output, u_min, u_max).
    pub action_scale: f64,
    /// Leading slots in which every controller observes its exact state and nobody transmits
    /// (the authors' "training samples"); the scheduler's queues start after them.
    pub warmup_slots: usize,
    pub divergence_bound: f64,
    pub horizon: usize,
    pub runs: usize,
    /// Global index of the first run of this call (a chunked call gives the same results).
    pub run_offset: u64,
    pub seed: u64,
    /// Worker threads (0: rayon's default). Results do not depend on it.
    pub threads: usize,
    /// Global run indices whose trajectories are recorded.
    pub trajectory_runs: Vec<u64>,
    pub injected: Option<Injected>,
}

/// Per-slot trajectories of one run, row-major over (K, M, .).
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub x_used: Vec<f64>,
    pub aoi: Vec<f64>,
    pub power: Vec<f64>,
    pub scheduled: Vec<i64>,
    pub success: Vec<bool>,
}

/// Time-averaged outcome of one run, per system (NaN when the run diverged).
#[derive(Debug, Clone)]
pub struct RunOutput {
    pub stability: Vec<f64>,
    pub control: Vec<f64>,
    pub aoi: Vec<f64>,
    pub power: Vec<f64>,
    pub comm: Vec<f64>,
    /// Slot and system at which the run was stopped, or -1.
    pub diverged_slot: i64,
    pub diverged_system: i64,
    /// Slots where A - B Phi was not Schur stable and Z = I was used (summed over systems).
    pub z_fallbacks: u64,
    /// Slots where the online gain fit was singular and the offline fit was used.
    pub gain_fallbacks: u64,
    pub transmissions: u64,
    pub successes: u64,
    /// Slots in which the scheduler chose differently from max-age (every scheduler).
    pub ca_differs: u64,
    /// Prediction error by age: sum of ||x_hat - x||^2 and count over (slot, system) with AoI
    /// beta(k-1) = a, for a = 1..AGE_BINS (the last bin holds every older age).
    pub pred_err_sq: Vec<f64>,
    pub pred_err_n: Vec<u64>,
    /// The same per shadow predictor, shadow-major (`shadow_predictors.len()` x AGE_BINS).
    pub shadow_err_sq: Vec<f64>,
    pub shadow_err_n: Vec<u64>,
    pub trajectory: Option<Trajectory>,
}

/// Most sub-channels of the uplink.
pub const CHANNEL_LIMIT: usize = 64;

/// Largest look-ahead of the value of information (its cost is linear in H per system and slot).
pub const VOI_HORIZON_LIMIT: usize = 1000;

/// Most shadow predictors of one call.
pub const SHADOW_LIMIT: usize = 16;

/// Age bins of the prediction-error accumulator.
pub const AGE_BINS: usize = 30;

/// Memory the outputs and recorded trajectories of one call may take (the machines have 24 GiB).
pub const MEMORY_LIMIT_BYTES: u128 = 8 << 30;
/// Plant-slots (runs x M x K) one call may simulate: about two days at 5 M plant-slots/s.
pub const PLANT_SLOT_LIMIT: u128 = 1_000_000_000_000;
/// Worker threads one call may start.
pub const THREAD_LIMIT: usize = 1024;

fn gib(bytes: u128) -> String {
    format!("{:.3} GiB", bytes as f64 / (1u128 << 30) as f64)
}

fn invalid(param: &str, expected: impl Into<String>, got: impl Into<String>) -> Error {
    Error::invalid(param, expected, got)
}

impl SimConfig {
    /// Checks every shape and domain; the simulation itself then cannot fail.
    pub fn validate(&self) -> Result<()> {
        let (d, n) = (self.d, self.n);
        if !(1..=4).contains(&d) || !(1..=2).contains(&n) {
            return Err(invalid(
                "state/action dimension",
                "1 <= D <= 4 and 1 <= N <= 2",
                format!("D = {d}, N = {n}"),
            ));
        }
        if self.systems.is_empty() {
            return Err(invalid("num_systems", "M >= 1", "0"));
        }
        if self.horizon == 0 {
            return Err(invalid("horizon", "K >= 1", "0"));
        }
        if self.policies.is_empty() {
            return Err(invalid("policies", "at least one policy", "none"));
        }
        self.check_resources()?;
        for (i, p) in self.policies.iter().enumerate() {
            p.validate(d, n).map_err(|e| {
                e.map_param(|p| {
                    if p.is_empty() {
                        String::new()
                    } else {
                        format!("policies[{i}].{p}")
                    }
                })
            })?;
        }
        for (m, s) in self.systems.iter().enumerate() {
            let sz = |name: &str, v: &[f64], want: usize| -> Result<()> {
                let p = format!("systems[{m}].{name}");
                if v.len() != want {
                    return Err(invalid(
                        &p,
                        format!("{want} values"),
                        format!("{}", v.len()),
                    ));
                }
                check_finite(&p, v.iter())
            };
            sz("A", &s.a, d * d)?;
            sz("B", &s.b, d * n)?;
            sz("W", &s.w, d * d)?;
            sz("W_factor", &s.w_factor, d * d)?;
            sz("Q", &s.q, d * d)?;
            sz("Y", &s.y, n * n)?;
            sz("eta", &s.eta, d)?;
            sz("x0", &s.x0, d)?;
            if s.tail == TailKind::Directional && d != 2 {
                return Err(invalid(
                    &format!("systems[{m}].tail"),
                    "D = 2 (position, velocity) for the directional tail indicator",
                    format!("D = {d}"),
                ));
            }
            if s.policy >= self.policies.len() {
                return Err(invalid(
                    &format!("systems[{m}].policy"),
                    format!("an index < {}", self.policies.len()),
                    format!("{}", s.policy),
                ));
            }
            if let PlantKind::MountainCar { alpha, b } = s.plant {
                if d != 2 || n != 1 {
                    return Err(invalid(
                        &format!("systems[{m}].plant"),
                        "D = 2, N = 1 for the mountain car",
                        format!("D = {d}, N = {n}"),
                    ));
                }
                check_finite(&format!("systems[{m}].alpha"), [alpha, b].iter())?;
            }
        }
        for (name, v) in [
            ("p_max", self.p_max_mw),
            ("n0", self.n0),
            ("bandwidth", self.bandwidth),
            ("gamma0", self.gamma0),
            ("v", self.v),
            ("action_scale", self.action_scale),
        ] {
            check_positive(name, v)?;
        }
        if let PowerPolicy::Fixed { p_mw } = self.power {
            if !(p_mw > 0.0 && p_mw <= self.p_max_mw) {
                return Err(invalid(
                    "p",
                    format!("0 < p <= P_max = {} mW", self.p_max_mw),
                    format!("{p_mw} mW"),
                ));
            }
        }
        if !(self.zeta > 0.0 && self.zeta <= 1.0) {
            return Err(invalid("zeta", "0 < zeta <= 1", format!("{}", self.zeta)));
        }
        for (name, v) in [("psi_beta", self.psi_beta), ("psi_p", self.psi_p)] {
            crate::error::check_nonnegative(name, v)?;
        }
        if self.u_min.is_nan() || self.u_max.is_nan() || self.u_min > self.u_max {
            return Err(invalid(
                "u_max",
                format!("u_max >= u_min = {}", self.u_min),
                format!("{}", self.u_max),
            ));
        }
        check_positive("divergence_bound", self.divergence_bound)?;
        if !(1..=CHANNEL_LIMIT).contains(&self.channels) {
            return Err(invalid(
                "channels",
                format!("1 <= C <= {CHANNEL_LIMIT} sub-channels"),
                format!("{}", self.channels),
            ));
        }
        if self.scheduler == SchedulerKind::Learned {
            match &self.scorer {
                Some(net) => net.validate()?,
                None => {
                    return Err(invalid(
                        "scheduler",
                        "a scorer network with the `learned` scheduler",
                        "none",
                    ))
                }
            }
        }
        if !(1..=VOI_HORIZON_LIMIT).contains(&self.voi_horizon) {
            return Err(invalid(
                "voi_horizon",
                format!("1 <= H <= {VOI_HORIZON_LIMIT} slots"),
                format!("{}", self.voi_horizon),
            ));
        }
        check_positive("dpp_aoi_budget", self.dpp_aoi_budget)?;
        check_positive("dpp_power_budget", self.dpp_power_budget)?;
        for (name, w) in [
            ("arima_window", self.arima_window),
            ("gain_window", self.gain_window),
        ] {
            if w == 0 {
                return Err(invalid(name, "a window size >= 1", "0"));
            }
        }
        let arima_used = self.predictor == PredictorKind::Arima
            || self
                .shadow_predictors
                .iter()
                .any(|s| s.kind == PredictorKind::Arima);
        if self.arima_window < self.arima_order.min_points() && arima_used {
            return Err(invalid(
                "arima_window",
                format!(
                    ">= p+d+q+2 = {} for the ARIMA order",
                    self.arima_order.min_points()
                ),
                format!("{}", self.arima_window),
            ));
        }
        self.gpr.validate()?;
        if self.shadow_predictors.len() > SHADOW_LIMIT {
            return Err(invalid(
                "shadow_predictors",
                format!("at most {SHADOW_LIMIT} predictors"),
                format!("{}", self.shadow_predictors.len()),
            ));
        }
        if self.omega_obs.len() != d * d {
            return Err(invalid(
                "omega",
                format!("{d} x {d} values"),
                format!("{}", self.omega_obs.len()),
            ));
        }
        check_finite("omega", self.omega_obs.iter())?;
        if self.s_prior.len() != d * d {
            return Err(invalid(
                "S",
                format!("{d} x {d} values"),
                format!("{}", self.s_prior.len()),
            ));
        }
        if let Some(inj) = &self.injected {
            let (r, k, m) = (self.runs, self.horizon, self.systems.len());
            let want = [
                ("injected.plant", inj.plant.len(), r * k * m * d),
                (
                    "injected.channel",
                    inj.channel.len(),
                    r * k * m * self.channels * self.channel.normals_per_draw(d),
                ),
                (
                    "injected.receiver",
                    inj.receiver.len(),
                    r * k * m * self.channel.rows(d),
                ),
                ("injected.uniform", inj.uniform.len(), r * k * self.channels),
                ("injected.policy", inj.policy.len(), r * k * m * n),
                (
                    "injected.restarts",
                    inj.restarts.len(),
                    r * k * m * self.gpr.restart_draws(d),
                ),
            ];
            for (name, got, w) in want {
                if got != w {
                    return Err(invalid(
                        name,
                        format!("{w} values (runs x horizon x systems x draws)"),
                        format!("{got}"),
                    ));
                }
            }
        }
        Ok(())
    }
}

impl SimConfig {
    /// Sizes that drive memory and time, checked before anything is allocated (u128 arithmetic:
    /// no product can overflow).
    fn check_resources(&self) -> Result<()> {
        let (m, k, r) = (
            self.systems.len() as u128,
            self.horizon as u128,
            self.runs as u128,
        );
        let (d, n) = (self.d as u128, self.n as u128);
        if self.threads > THREAD_LIMIT {
            return Err(Error::resource(
                "threads",
                format!("{} threads", self.threads),
                format!("{THREAD_LIMIT}"),
            ));
        }
        let slots = r * m * k;
        if slots > PLANT_SLOT_LIMIT {
            return Err(Error::resource(
                "horizon",
                format!("runs x systems x horizon = {slots} plant-slots"),
                format!("{PLANT_SLOT_LIMIT} plant-slots"),
            ));
        }
        let first = self.run_offset as u128;
        let recorded = self
            .trajectory_runs
            .iter()
            .filter(|&&i| (i as u128) >= first && (i as u128) < first + r)
            .count() as u128;
        // Per run: 5 per-system outputs and the prediction-error bins; per recorded run and slot:
        // x, x_used, u, aoi, power per system, and the schedule.
        let outputs = r * (5 * m + 2 * AGE_BINS as u128 + 8) * 8;
        let traj = recorded * k * (m * (2 * d + n + 2) * 8 + 9 * self.channels as u128);
        let bytes = outputs + traj;
        if bytes > MEMORY_LIMIT_BYTES {
            let param = if traj > outputs {
                "trajectories"
            } else {
                "runs"
            };
            return Err(Error::resource(
                param,
                format!("{} for outputs and trajectories", gib(bytes)),
                gib(MEMORY_LIMIT_BYTES),
            ));
        }
        Ok(())
    }
}

/// Runs the simulation: one `RunOutput` per run, in run order.
pub fn simulate(cfg: &SimConfig) -> Result<Vec<RunOutput>> {
    simulate_cancellable(cfg, &AtomicBool::new(false))
}

/// [`simulate`] that stops within 16 slots of every run once `cancel` is set,
/// returning `Error::Cancelled` (the bindings set it on Ctrl-C).
pub fn simulate_cancellable(cfg: &SimConfig, cancel: &AtomicBool) -> Result<Vec<RunOutput>> {
    cfg.validate()?;
    if cfg.scheduler == SchedulerKind::External {
        return Err(invalid(
            "scheduler",
            "a scheduler of the core (external decisions are the scheduling environment's)",
            "external",
        ));
    }
    macro_rules! dispatch {
        ($(($d:literal, $n:literal)),*) => {
            match (cfg.d, cfg.n) {
                $(($d, $n) => run_all::<$d, $n>(cfg, cancel),)*
                _ => unreachable!("validated dimensions"),
            }
        };
    }
    dispatch!(
        (1, 1),
        (1, 2),
        (2, 1),
        (2, 2),
        (3, 1),
        (3, 2),
        (4, 1),
        (4, 2)
    )
}

pub(crate) struct Prepared<const D: usize, const N: usize> {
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
    /// The per-system matrices, the receiver's prior and the look-aheads of a validated config.
    pub(crate) fn new(cfg: &SimConfig) -> Result<Self> {
        let s_prior = mat::<D, D>(&cfg.s_prior);
        crate::channel::check_symmetric("S", &s_prior)?;
        let s_inv = Cholesky::new(s_prior)
            .ok_or_else(|| Error::NotPositiveDefinite { param: "S".into() })?
            .inverse();
        let gains: Vec<SMatrix<f64, N, D>> = cfg
            .policies
            .iter()
            .map(|p| mat::<N, D>(&p.offline_gain(D, N, cfg.u_min, cfg.u_max)) * cfg.action_scale)
            .collect();
        Ok(Prepared::<D, N> {
            a: cfg.systems.iter().map(|s| mat(&s.a)).collect(),
            b: cfg.systems.iter().map(|s| mat(&s.b)).collect(),
            w: cfg.systems.iter().map(|s| mat(&s.w)).collect(),
            wl: cfg.systems.iter().map(|s| mat(&s.w_factor)).collect(),
            q: cfg.systems.iter().map(|s| mat(&s.q)).collect(),
            y: cfg.systems.iter().map(|s| mat(&s.y)).collect(),
            offline_gain: cfg.systems.iter().map(|s| gains[s.policy]).collect(),
            s_inv,
            s_prior,
            lookahead: match crate::slot::pricing_horizon(cfg) {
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

fn run_all<const D: usize, const N: usize>(
    cfg: &SimConfig,
    cancel: &AtomicBool,
) -> Result<Vec<RunOutput>> {
    let prep = Prepared::<D, N>::new(cfg)?;
    let work = || -> Vec<RunOutput> {
        (0..cfg.runs)
            .into_par_iter()
            .map(|r| {
                crate::slot::run_one::<D, N>(crate::slot::Borrowed { cfg, prep: &prep }, r, cancel)
            })
            .collect()
    };
    let outs = if cfg.threads == 1 || cfg.runs <= 1 {
        // No pool to build (it costs more than a short simulation): the runs one after another.
        (0..cfg.runs)
            .map(|r| {
                crate::slot::run_one::<D, N>(crate::slot::Borrowed { cfg, prep: &prep }, r, cancel)
            })
            .collect()
    } else if cfg.threads == 0 {
        work()
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(cfg.threads)
            .build()
            .map_err(|e| invalid("threads", "a thread count the OS can start", e.to_string()))?;
        pool.install(work)
    };
    if cancel.load(Ordering::Relaxed) {
        return Err(Error::Cancelled);
    }
    Ok(outs)
}

/// One plant transition, eq. (1) for `Linear`; the mountain car of DESIGN.md otherwise
/// (x = [delta, v], D = 2, N = 1): v' = v + u + alpha sin(b delta) + w_2, delta' = delta + v' + w_1.
#[inline]
pub fn step_plant<const D: usize, const N: usize>(
    plant: PlantKind,
    a: &SMatrix<f64, D, D>,
    b: &SMatrix<f64, D, N>,
    x: &SVector<f64, D>,
    u: &SVector<f64, N>,
    w: &SVector<f64, D>,
) -> SVector<f64, D> {
    match plant {
        PlantKind::Linear => a * x + b * u + w,
        PlantKind::MountainCar { alpha, b: freq } => {
            let mut xn = *x;
            if D == 2 {
                let v_next = x[1] + u[0] + alpha * (freq * x[0]).sin() + w[1];
                xn[0] = x[0] + v_next + w[0];
                xn[1] = v_next;
            }
            xn
        }
    }
}

/// Stage cost of eq. (7): (x^T Q x f, u^T Y u) with the tail indicator f of `tail`
/// (eta = 0 with `TailKind::Any` gives the classic LQR cost).
#[inline]
pub fn stage_cost<const D: usize, const N: usize>(
    x: &SVector<f64, D>,
    u: &SVector<f64, N>,
    q: &SMatrix<f64, D, D>,
    y: &SMatrix<f64, N, N>,
    eta: &[f64],
    kind: TailKind,
) -> (f64, f64) {
    let tail = match kind {
        TailKind::Any => x.iter().zip(eta).any(|(xi, e)| xi.abs() > *e),
        TailKind::Position => x[0].abs() > eta[0],
        TailKind::Directional => {
            let (p, v) = (x[0], x[1]);
            let toward = if p < 0.0 {
                (0.0..=eta[1]).contains(&v)
            } else {
                (-eta[1]..=0.0).contains(&v)
            };
            !(p.abs() <= eta[0] && toward)
        }
    };
    let stab = if tail { x.dot(&(q * x)) } else { 0.0 };
    (stab, u.dot(&(y * u)))
}

/// A batch of independent environments stepped at once (the RL vector env): clips each action to
/// [u_min, u_max], returns the stage costs at (x, u) and writes the next states.
pub struct EnvBatch<'a> {
    pub plant: PlantKind,
    pub a: &'a [f64],
    pub b: &'a [f64],
    pub w_factor: &'a [f64],
    pub q: &'a [f64],
    pub y: &'a [f64],
    pub eta: &'a [f64],
    pub tail: TailKind,
    pub u_min: f64,
    pub u_max: f64,
}

/// Steps every environment of `x` (E x D, row-major) with actions `u` (E x N) and standard normal
/// draws `z` (E x D); writes `x_next` and the stage costs (stability, control) per environment.
#[allow(clippy::too_many_arguments)]
pub fn env_step(
    env: &EnvBatch<'_>,
    d: usize,
    n: usize,
    x: &[f64],
    u: &[f64],
    z: &[f64],
    x_next: &mut [f64],
    costs: &mut [f64],
) -> Result<()> {
    macro_rules! dispatch {
        ($(($dd:literal, $nn:literal)),*) => {
            match (d, n) {
                $(($dd, $nn) => env_step_fixed::<$dd, $nn>(env, x, u, z, x_next, costs),)*
                _ => Err(invalid("state/action dimension", "1 <= D <= 4 and 1 <= N <= 2", format!("D = {d}, N = {n}"))),
            }
        };
    }
    let e = x.len() / d.max(1);
    for (name, got, want) in [
        ("x", x.len(), e * d),
        ("u", u.len(), e * n),
        ("z", z.len(), e * d),
        ("A", env.a.len(), d * d),
        ("B", env.b.len(), d * n),
        ("W_factor", env.w_factor.len(), d * d),
        ("Q", env.q.len(), d * d),
        ("Y", env.y.len(), n * n),
        ("eta", env.eta.len(), d),
        ("x_next", x_next.len(), e * d),
        ("costs", costs.len(), 2 * e),
    ] {
        if got != want {
            return Err(invalid(name, format!("{want} values"), format!("{got}")));
        }
    }
    if matches!(env.plant, PlantKind::MountainCar { .. }) && (d, n) != (2, 1) {
        return Err(invalid(
            "plant",
            "D = 2, N = 1 for the mountain car",
            format!("D = {d}, N = {n}"),
        ));
    }
    if env.tail == TailKind::Directional && d != 2 {
        return Err(invalid(
            "tail",
            "D = 2 (position, velocity) for the directional tail indicator",
            format!("D = {d}"),
        ));
    }
    check_finite("u", u.iter())?;
    dispatch!(
        (1, 1),
        (1, 2),
        (2, 1),
        (2, 2),
        (3, 1),
        (3, 2),
        (4, 1),
        (4, 2)
    )
}

fn env_step_fixed<const D: usize, const N: usize>(
    env: &EnvBatch<'_>,
    x: &[f64],
    u: &[f64],
    z: &[f64],
    x_next: &mut [f64],
    costs: &mut [f64],
) -> Result<()> {
    let a = mat::<D, D>(env.a);
    let b = mat::<D, N>(env.b);
    let l = mat::<D, D>(env.w_factor);
    let q = mat::<D, D>(env.q);
    let y = mat::<N, N>(env.y);
    for i in 0..x.len() / D {
        let xi = SVector::<f64, D>::from_column_slice(&x[i * D..(i + 1) * D]);
        let ui = SVector::<f64, N>::from_column_slice(&u[i * N..(i + 1) * N])
            .map(|v| v.max(env.u_min).min(env.u_max));
        let w = l * SVector::<f64, D>::from_column_slice(&z[i * D..(i + 1) * D]);
        let (stab, ctrl) = stage_cost(&xi, &ui, &q, &y, env.eta, env.tail);
        costs[2 * i] = stab;
        costs[2 * i + 1] = ctrl;
        x_next[i * D..(i + 1) * D]
            .copy_from_slice(step_plant(env.plant, &a, &b, &xi, &ui, &w).as_slice());
    }
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tail_indicators() {
        let q = SMatrix::<f64, 2, 2>::identity();
        let y = SMatrix::<f64, 1, 1>::identity();
        let u = SVector::<f64, 1>::zeros();
        let eta = [0.1, 0.1];
        let f = |x: [f64; 2], k: TailKind| {
            stage_cost(&SVector::<f64, 2>::from(x), &u, &q, &y, &eta, k).0 > 0.0
        };
        // Inside the position band, velocity pointing back to the origin: no tail cost.
        assert!(!f([-0.05, 0.05], TailKind::Directional));
        assert!(!f([0.05, -0.05], TailKind::Directional));
        // Same position, velocity pointing away: charged by the directional indicator only.
        assert!(f([-0.05, -0.05], TailKind::Directional));
        assert!(!f([-0.05, -0.05], TailKind::Any));
        // Velocity outside the band: charged by `any`, not by `position`.
        assert!(f([0.05, 0.5], TailKind::Any));
        assert!(!f([0.05, 0.5], TailKind::Position));
        assert!(f([0.5, 0.0], TailKind::Position));
    }
}
