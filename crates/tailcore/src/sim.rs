//! The whole-horizon WNCS simulator (Sections II-IV, Algorithm 1 step 2): runs x systems x K
//! slots in one call, runs in parallel with rayon, each run's randomness derived from
//! (seed, run index) only.
//!
//! Per slot k: every controller predicts its state (x_hat, Psi); channels are drawn; the
//! scheduler picks at most one sensor; the scheduled sensor transmits and is decoded by the MMSE
//! receiver (success iff gamma >= gamma_0); AoI, virtual queues and predictors are updated; each
//! controller applies its policy to the state it has; costs accumulate; the plants step.

use crate::arima::ArimaOrder;
use crate::channel::{
    channel_from_normals, mmse_cov_info, transmit_power, ChannelKind, PowerPolicy,
};
pub use crate::draws::Injected;
use crate::draws::{Draws, Source};
use crate::error::{check_finite, check_positive, Error, Result};
use crate::lyapunov::{dlyap_fixed, fit_gain_normal, g_l, upsilon_gamma};
use crate::observation;
use crate::policy::Policy;
use crate::predictor::gpr::{GprOptions, GprPredictor, GprTarget};
use crate::predictor::residual::ResidualGpr;
use crate::predictor::{
    arima::{predict_batch, ArimaPredictor, BatchScratch},
    kalman::KalmanPredictor,
    none::NoPrediction,
    Context, Model, Observation, Predictor, Scratch,
};
use crate::rng::Rng;
use crate::scheduler::{
    control_aware::ControlAware,
    dpp::Dpp,
    max_age::MaxAge,
    max_age_choose,
    random::RandomScheduler,
    round_robin::RoundRobin,
    voi::{value as voi_value, Lookahead, Voi, Weights},
    whittle::Whittle,
    CaParams, Loops, Outcome, Scheduler, SlotView,
};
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
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PredictorKind {
    None,
    Arima,
    Gpr,
    Kalman,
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
    pub predictor: PredictorKind,
    pub gpr: GprOptions,
    pub arima_order: ArimaOrder,
    pub arima_window: usize,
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
    pub trajectory: Option<Trajectory>,
}

/// Largest look-ahead of the value of information (its cost is linear in H per system and slot).
pub const VOI_HORIZON_LIMIT: usize = 1000;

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
        if self.arima_window < self.arima_order.min_points()
            && self.predictor == PredictorKind::Arima
        {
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
                    r * k * m * self.channel.normals_per_draw(d),
                ),
                (
                    "injected.receiver",
                    inj.receiver.len(),
                    r * k * m * self.channel.rows(d),
                ),
                ("injected.uniform", inj.uniform.len(), r * k),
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
        let traj = recorded * k * (m * (2 * d + n + 2) * 8 + 9);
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

/// Slots between two looks at the cancellation flag.
const CANCEL_CHECK_SLOTS: usize = 16;

/// [`simulate`] that stops within `CANCEL_CHECK_SLOTS` slots of every run once `cancel` is set,
/// returning `Error::Cancelled` (the bindings set it on Ctrl-C).
pub fn simulate_cancellable(cfg: &SimConfig, cancel: &AtomicBool) -> Result<Vec<RunOutput>> {
    cfg.validate()?;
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

struct Prepared<const D: usize, const N: usize> {
    a: Vec<SMatrix<f64, D, D>>,
    b: Vec<SMatrix<f64, D, N>>,
    w: Vec<SMatrix<f64, D, D>>,
    wl: Vec<SMatrix<f64, D, D>>,
    q: Vec<SMatrix<f64, D, D>>,
    y: Vec<SMatrix<f64, N, N>>,
    /// The offline fit of each system's applied action (action_scale included).
    offline_gain: Vec<SMatrix<f64, N, D>>,
    s_inv: SMatrix<f64, D, D>,
    s_prior: SMatrix<f64, D, D>,
    /// A^h and N_h of each system for the value of information (empty unless a scheduler prices).
    lookahead: Vec<Lookahead<D>>,
}

impl<const D: usize, const N: usize> Prepared<D, N> {
    fn model(&self, m: usize) -> Model<'_, D, N> {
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

fn run_all<const D: usize, const N: usize>(
    cfg: &SimConfig,
    cancel: &AtomicBool,
) -> Result<Vec<RunOutput>> {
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
    let prep = Prepared::<D, N> {
        a: cfg.systems.iter().map(|s| mat(&s.a)).collect(),
        b: cfg.systems.iter().map(|s| mat(&s.b)).collect(),
        w: cfg.systems.iter().map(|s| mat(&s.w)).collect(),
        wl: cfg.systems.iter().map(|s| mat(&s.w_factor)).collect(),
        q: cfg.systems.iter().map(|s| mat(&s.q)).collect(),
        y: cfg.systems.iter().map(|s| mat(&s.y)).collect(),
        offline_gain: cfg.systems.iter().map(|s| gains[s.policy]).collect(),
        s_inv,
        s_prior,
        lookahead: match pricing_horizon(cfg) {
            Some(h) => cfg
                .systems
                .iter()
                .map(|s| Lookahead::new(&mat(&s.a), &mat(&s.w), h))
                .collect(),
            None => Vec::new(),
        },
    };
    let work = || -> Vec<RunOutput> {
        (0..cfg.runs)
            .into_par_iter()
            .map(|r| run_one::<D, N>(cfg, &prep, r, cancel))
            .collect()
    };
    let outs = if cfg.threads == 1 || cfg.runs <= 1 {
        // No pool to build (it costs more than a short simulation): the runs one after another.
        (0..cfg.runs)
            .map(|r| run_one::<D, N>(cfg, &prep, r, cancel))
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

/// One plant and its controller during a run.
struct SysState<const D: usize, const N: usize> {
    x: SVector<f64, D>,
    last_rx: SVector<f64, D>,
    beta: f64,
    predictor: Predictor<D, N>,
    /// (used state, applied action) pairs of the online gain fit, eq. (12).
    gains: VecDeque<(SVector<f64, D>, SVector<f64, N>)>,
    stab: f64,
    ctrl: f64,
    aoi: f64,
    pow: f64,
}

fn new_predictor<const D: usize, const N: usize>(
    cfg: &SimConfig,
    x0: SVector<f64, D>,
) -> Predictor<D, N> {
    match cfg.predictor {
        PredictorKind::None => Predictor::None(NoPrediction),
        PredictorKind::Arima => {
            Predictor::Arima(ArimaPredictor::new(cfg.arima_order, cfg.arima_window))
        }
        PredictorKind::Gpr if cfg.gpr.target == GprTarget::Residual => Predictor::Residual(
            ResidualGpr::new(cfg.gpr.kernel, cfg.gpr.hyper, cfg.gpr.window, x0),
        ),
        PredictorKind::Gpr => Predictor::Gpr(GprPredictor::new(cfg.gpr)),
        PredictorKind::Kalman => Predictor::Kalman(KalmanPredictor::new(x0)),
    }
}

/// The look-ahead of the schedulers that price a reception.
fn pricing_horizon(cfg: &SimConfig) -> Option<usize> {
    matches!(cfg.scheduler, SchedulerKind::Voi | SchedulerKind::Dpp).then_some(cfg.voi_horizon)
}

fn new_scheduler(cfg: &SimConfig) -> Scheduler {
    let flat = |f: fn(&SystemSpec) -> &Vec<f64>| -> Vec<f64> {
        cfg.systems.iter().flat_map(|s| f(s).iter().copied()).collect()
    };
    match cfg.scheduler {
        SchedulerKind::Voi => Scheduler::Voi(Voi {
            horizon: cfg.voi_horizon,
        }),
        SchedulerKind::Whittle => Scheduler::Whittle(Whittle::new(
            cfg.d,
            flat(|s| &s.a),
            flat(|s| &s.w),
            flat(|s| &s.q),
        )),
        SchedulerKind::Dpp => Scheduler::Dpp(Dpp::new(
            cfg.v,
            cfg.voi_horizon,
            cfg.dpp_aoi_budget,
            cfg.dpp_power_budget,
            cfg.systems.len(),
        )),
        SchedulerKind::RoundRobin => Scheduler::RoundRobin(RoundRobin),
        SchedulerKind::MaxAge => Scheduler::MaxAge(MaxAge),
        SchedulerKind::Random => Scheduler::Random(RandomScheduler),
        SchedulerKind::ControlAware => Scheduler::ControlAware(ControlAware::new(
            CaParams {
                v: cfg.v,
                psi_beta: cfg.psi_beta,
                psi_p: cfg.psi_p,
                b_max: cfg.horizon as f64,
            },
            cfg.systems.len(),
        )),
    }
}

fn run_one<const D: usize, const N: usize>(
    cfg: &SimConfig,
    prep: &Prepared<D, N>,
    r: usize,
    cancel: &AtomicBool,
) -> RunOutput {
    let mm = cfg.systems.len();
    let kk = cfg.horizon;
    let run_index = cfg.run_offset + r as u64;
    let mut draws = Draws::new(
        Rng::for_run(cfg.seed, run_index),
        cfg.injected.as_ref().map(|i| (i, r)),
        mm,
        kk,
    );
    let record = cfg.trajectory_runs.contains(&run_index);
    let mut traj = record.then(|| Trajectory {
        x: Vec::with_capacity(kk * mm * D),
        u: Vec::with_capacity(kk * mm * N),
        x_used: Vec::with_capacity(kk * mm * D),
        aoi: Vec::with_capacity(kk * mm),
        power: Vec::with_capacity(kk * mm),
        scheduled: Vec::with_capacity(kk),
        success: Vec::with_capacity(kk),
    });
    let mut scheduler = new_scheduler(cfg);
    let priced = scheduler.pricing().is_some();
    let mut loops = Loops::default();
    if priced {
        loops = Loops {
            d: D,
            n: N,
            x_hat: vec![0.0; mm * D],
            psi: vec![0.0; mm * D * D],
            v: vec![0.0; mm * D * D],
            gain: vec![0.0; mm * N * D],
            q: cfg.systems.iter().flat_map(|s| s.q.iter().copied()).collect(),
            y: cfg.systems.iter().flat_map(|s| s.y.iter().copied()).collect(),
            value: vec![0.0; mm],
        };
    }
    let mut differs = 0u64;
    let mut st: Vec<SysState<D, N>> = cfg
        .systems
        .iter()
        .map(|s| {
            let x0 = SVector::<f64, D>::from_column_slice(&s.x0);
            SysState {
                x: x0,
                last_rx: x0,
                beta: 1.0,
                predictor: new_predictor(cfg, x0),
                gains: VecDeque::new(),
                stab: 0.0,
                ctrl: 0.0,
                aoi: 0.0,
                pow: 0.0,
            }
        })
        .collect();
    let omega = &cfg.omega_obs;
    let rows = cfg.channel.rows(D);
    let nh = cfg.channel.normals_per_draw(D);
    let nv = cfg.channel.noise_var(cfg.n0);
    let mut zbuf = vec![0.0; nh];
    let mut fs = vec![0.0; mm * rows * D];
    let mut ftf = vec![SMatrix::<f64, D, D>::zeros(); mm];
    let mut p_tx = vec![0.0; mm];
    let mut p_hat = vec![0.0; mm];
    let mut elig = vec![false; mm];
    let mut x_hat = vec![SVector::<f64, D>::zeros(); mm];
    let mut psi = vec![SMatrix::<f64, D, D>::zeros(); mm];
    let mut gl = vec![0.0; mm];
    let mut betas = vec![0.0; mm];
    let mut rxbuf = vec![0.0; rows];
    let mut wz = [0.0; D];
    let mut ubuf = [0.0; N];
    let mut pz = [0.0; N];
    let mut mlp_buf = (Vec::new(), Vec::new());
    let mut obs_buf = Vec::with_capacity(D + 2);
    let mut scratch = Scratch::default();
    let arima_batch = st
        .iter()
        .all(|s| matches!(&s.predictor, Predictor::Arima(p) if p.batches()));
    let mut arima_scratch = BatchScratch::default();
    let mut last_rx_buf = vec![SVector::<f64, D>::zeros(); mm];
    let mut pred_out = vec![(SVector::<f64, D>::zeros(), SMatrix::<f64, D, D>::zeros()); mm];
    let mut pred_err_sq = vec![0.0; AGE_BINS];
    let mut pred_err_n = vec![0u64; AGE_BINS];
    let (mut z_fallbacks, mut gain_fallbacks, mut transmissions, mut successes) =
        (0u64, 0u64, 0u64, 0u64);
    let mut diverged: Option<(usize, usize)> = None;

    'slots: for k in 0..kk {
        // The result is discarded when cancelled: stop this run at once.
        if k % CANCEL_CHECK_SLOTS == 0 && cancel.load(Ordering::Relaxed) {
            break 'slots;
        }
        let warmup = k < cfg.warmup_slots;
        let mut chosen = None;
        let mut rx: Option<(usize, SVector<f64, D>, SMatrix<f64, D, D>)> = None;
        if !warmup {
            // 1. Predictions for every controller (what it knows before this slot's reception).
            //    ARIMA's M x D fits are independent and run lane-parallel (same numbers).
            if arima_batch {
                for (buf, s) in last_rx_buf.iter_mut().zip(&st) {
                    *buf = s.last_rx;
                }
                let mut preds: Vec<&mut ArimaPredictor<D>> = st
                    .iter_mut()
                    .filter_map(|s| match &mut s.predictor {
                        Predictor::Arima(p) => Some(p),
                        _ => None,
                    })
                    .collect();
                predict_batch(
                    &mut preds,
                    &last_rx_buf,
                    &prep.w,
                    &mut arima_scratch,
                    &mut pred_out,
                );
                for m in 0..mm {
                    (x_hat[m], psi[m]) = pred_out[m];
                }
            }
            for m in 0..mm {
                let s = &mut st[m];
                if !arima_batch {
                    let mut ctx = Context {
                        model: prep.model(m),
                        m,
                        last_rx: s.last_rx,
                        draws: &mut draws,
                        scratch: &mut scratch,
                    };
                    (x_hat[m], psi[m]) = s.predictor.predict(k, &mut ctx);
                }
                let bin = (s.beta as usize).clamp(1, AGE_BINS) - 1;
                pred_err_sq[bin] += (x_hat[m] - s.x).norm_squared();
                pred_err_n[bin] += 1;
            }
            // 2. Channels, powers and eligibility.
            for m in 0..mm {
                draws.fill(Source::Channel, k, m, &mut zbuf);
                let f = &mut fs[m * rows * D..(m + 1) * rows * D];
                let h2 = channel_from_normals(cfg.channel, D, &zbuf, omega, f);
                let mut g = SMatrix::<f64, D, D>::zeros();
                for row in 0..rows {
                    for i in 0..D {
                        for j in 0..D {
                            g[(i, j)] += f[row * D + i] * f[row * D + j];
                        }
                    }
                }
                ftf[m] = g;
                let (p, ok) = transmit_power(
                    cfg.power,
                    h2,
                    cfg.gamma0,
                    cfg.n0,
                    cfg.bandwidth,
                    cfg.p_max_mw,
                );
                p_tx[m] = p;
                elig[m] = ok;
                p_hat[m] = p / cfg.p_max_mw;
                betas[m] = st[m].beta;
            }
            // 3. Scheduling; the stability bound G_l(c) of eq. (21) only when the scheduler uses it.
            if scheduler.needs_bound() {
                for m in 0..mm {
                    let phi = current_gain(prep, &st[m], m, cfg.gain_window, &mut gain_fallbacks);
                    let bphi = prep.b[m] * phi;
                    let ac = prep.a[m] - bphi;
                    let z = match dlyap_fixed(&ac, &SMatrix::<f64, D, D>::identity()) {
                        Some(z) => z,
                        None => {
                            z_fallbacks += 1;
                            SMatrix::identity()
                        }
                    };
                    let v =
                        mmse_cov_info(&prep.s_inv, &ftf[m], p_tx[m], nv).unwrap_or(prep.s_prior);
                    let (ups, gam) = upsilon_gamma(
                        &prep.a[m], &prep.b[m], &phi, &z, &x_hat[m], &psi[m], &v, &prep.w[m],
                        cfg.zeta,
                    );
                    gl[m] = g_l(ups, gam);
                }
            }
            if priced {
                price::<D, N>(
                    cfg,
                    prep,
                    &st,
                    &x_hat,
                    &psi,
                    &ftf,
                    &p_tx,
                    nv,
                    &mut loops,
                    &mut gain_fallbacks,
                );
            }
            let view = SlotView {
                k,
                beta: &betas,
                p_hat: &p_hat,
                eligible: &elig,
                bound: &gl,
                loops: priced.then_some(&loops),
            };
            chosen = scheduler.choose(&view, &mut || draws.uniform(k));
            if chosen != max_age_choose(&betas, &elig) {
                differs += 1;
            }
            // 4. Transmission and MMSE decoding.
            if let Some(c) = chosen {
                transmissions += 1;
                if elig[c] {
                    successes += 1;
                    let p = p_tx[c];
                    let v = mmse_cov_info(&prep.s_inv, &ftf[c], p, nv).unwrap_or(prep.s_prior);
                    draws.fill(Source::Receiver, k, c, &mut rxbuf);
                    let f = &fs[c * rows * D..(c + 1) * rows * D];
                    let x = st[c].x;
                    // F^T y with y = sqrt(p) F x + n.
                    let mut fty = SVector::<f64, D>::zeros();
                    for row in 0..rows {
                        let mut yr = rxbuf[row] * nv.sqrt();
                        for j in 0..D {
                            yr += p.sqrt() * f[row * D + j] * x[j];
                        }
                        for i in 0..D {
                            fty[i] += f[row * D + i] * yr;
                        }
                    }
                    let x_tilde = v * fty * (p.sqrt() / nv);
                    rx = Some((c, x_tilde, v));
                }
            }
            // 5. AoI and the scheduler's state.
            for m in 0..mm {
                let ok = rx.as_ref().is_some_and(|(c, _, _)| *c == m);
                st[m].beta = if ok { 1.0 } else { st[m].beta + 1.0 };
                betas[m] = st[m].beta;
            }
            scheduler.update(&Outcome {
                chosen,
                success: rx.as_ref().map(|(c, _, _)| *c),
                beta: &betas,
                p_hat: &p_hat,
                bound: &gl,
            });
        }
        if let Some(t) = traj.as_mut() {
            t.scheduled.push(chosen.map_or(-1, |c| c as i64));
            t.success.push(rx.is_some());
        }
        // 6. Control, costs, predictor updates, plant step.
        for m in 0..mm {
            let spec = &cfg.systems[m];
            let s = &mut st[m];
            let fresh = if warmup {
                // Fully observed: the exact state, known without error.
                Some((s.x, SMatrix::<f64, D, D>::zeros()))
            } else {
                rx.as_ref()
                    .filter(|(c, _, _)| *c == m)
                    .map(|(_, xt, v)| (*xt, *v))
            };
            let policy = &cfg.policies[spec.policy];
            let (used, applied) = match &fresh {
                Some((xt, _)) => (*xt, true),
                None if s.predictor.acts_without_reception() => (x_hat[m], true),
                None => (s.last_rx, false),
            };
            let mut u = SVector::<f64, N>::zeros();
            if applied {
                if policy.is_stochastic() {
                    draws.fill(Source::Policy, k, m, &mut pz);
                }
                let cov_trace = match &fresh {
                    Some((_, v)) => v.trace(),
                    None => psi[m].trace(),
                };
                observation::fill(
                    policy.input(),
                    used.as_slice(),
                    s.beta,
                    cov_trace,
                    &mut obs_buf,
                );
                policy.sample(&obs_buf, &pz, cfg.u_min, cfg.u_max, &mut ubuf, &mut mlp_buf);
                u = SVector::<f64, N>::from_column_slice(&ubuf) * cfg.action_scale;
            }
            let x = s.x;
            let (stab, ctrl) = stage_cost(&x, &u, &prep.q[m], &prep.y[m], &spec.eta, spec.tail);
            s.stab += stab;
            s.ctrl += ctrl;
            s.aoi += s.beta;
            let a = chosen == Some(m);
            if a {
                s.pow += p_hat[m];
            }
            if let Some(t) = traj.as_mut() {
                t.x.extend_from_slice(x.as_slice());
                t.u.extend_from_slice(u.as_slice());
                t.x_used.extend_from_slice(used.as_slice());
                t.aoi.push(s.beta);
                t.power.push(if a { p_hat[m] } else { 0.0 });
            }
            if applied {
                if s.gains.len() == cfg.gain_window {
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
                psi: if warmup { SMatrix::zeros() } else { psi[m] },
            };
            s.predictor.observe(&obs, &prep.model(m));
            // Plant step.
            for zi in wz.iter_mut() {
                *zi = 0.0;
            }
            draws.fill(Source::Plant, k, m, &mut wz);
            let w = prep.wl[m] * SVector::<f64, D>::from_column_slice(&wz);
            s.x = step_plant(spec.plant, &prep.a[m], &prep.b[m], &x, &u, &w);
            if s.x
                .iter()
                .any(|v| !v.is_finite() || v.abs() > cfg.divergence_bound)
            {
                diverged = Some((k, m));
                break 'slots;
            }
        }
    }

    if let (Some((kd, _)), Some(t)) = (diverged, traj.as_mut()) {
        // Keep whole slots only: the diverged slot was recorded for some systems.
        t.x.truncate(kd * mm * D);
        t.u.truncate(kd * mm * N);
        t.x_used.truncate(kd * mm * D);
        t.aoi.truncate(kd * mm);
        t.power.truncate(kd * mm);
        t.scheduled.truncate(kd);
        t.success.truncate(kd);
    }
    let nan = || vec![f64::NAN; mm];
    let mut out = RunOutput {
        stability: nan(),
        control: nan(),
        aoi: nan(),
        power: nan(),
        comm: nan(),
        diverged_slot: diverged.map_or(-1, |(k, _)| k as i64),
        diverged_system: diverged.map_or(-1, |(_, m)| m as i64),
        z_fallbacks,
        gain_fallbacks,
        transmissions,
        successes,
        ca_differs: differs,
        pred_err_sq,
        pred_err_n,
        trajectory: traj,
    };
    if diverged.is_none() {
        let kf = kk as f64;
        for (m, s) in st.iter().enumerate() {
            out.stability[m] = s.stab / kf;
            out.control[m] = s.ctrl / kf;
            out.aoi[m] = s.aoi / kf;
            out.power[m] = s.pow / kf;
            out.comm[m] =
                cfg.psi_beta * (1.0 + out.aoi[m]).ln() + cfg.psi_p * (1.0 + out.power[m]).ln();
        }
    }
    out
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

/// The pricing stage: fills `loops` (x_hat, Psi, the V a reception would leave, the gain Phi and
/// the value of information of every system) for the schedulers that price a reception.
#[allow(clippy::too_many_arguments)]
fn price<const D: usize, const N: usize>(
    cfg: &SimConfig,
    prep: &Prepared<D, N>,
    st: &[SysState<D, N>],
    x_hat: &[SVector<f64, D>],
    psi: &[SMatrix<f64, D, D>],
    ftf: &[SMatrix<f64, D, D>],
    p_tx: &[f64],
    nv: f64,
    loops: &mut Loops,
    gain_fallbacks: &mut u64,
) {
    for m in 0..st.len() {
        let phi = current_gain(prep, &st[m], m, cfg.gain_window, gain_fallbacks);
        let v = if p_tx[m] > 0.0 {
            mmse_cov_info(&prep.s_inv, &ftf[m], p_tx[m], nv).unwrap_or(prep.s_prior)
        } else {
            prep.s_prior
        };
        let wts = Weights {
            q: &prep.q[m],
            y: &prep.y[m],
            eta: &cfg.systems[m].eta,
        };
        loops.value[m] = voi_value(
            &prep.lookahead[m],
            &prep.a[m],
            &prep.b[m],
            &phi,
            &wts,
            &x_hat[m],
            &psi[m],
            &v,
        );
        loops.x_hat[m * D..(m + 1) * D].copy_from_slice(x_hat[m].as_slice());
        for i in 0..D {
            for j in 0..D {
                loops.psi[(m * D + i) * D + j] = psi[m][(i, j)];
                loops.v[(m * D + i) * D + j] = v[(i, j)];
            }
        }
        for i in 0..N {
            for j in 0..D {
                loops.gain[(m * N + i) * D + j] = phi[(i, j)];
            }
        }
    }
}

/// Phi of eq. (12) from the last `window` (used state, action) pairs, or the policy's offline fit.
fn current_gain<const D: usize, const N: usize>(
    prep: &Prepared<D, N>,
    s: &SysState<D, N>,
    m: usize,
    window: usize,
    fallbacks: &mut u64,
) -> SMatrix<f64, N, D> {
    if s.gains.len() < window {
        return prep.offline_gain[m];
    }
    let mut xtx = SMatrix::<f64, D, D>::zeros();
    let mut xtu = SMatrix::<f64, D, N>::zeros();
    for (x, u) in &s.gains {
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
