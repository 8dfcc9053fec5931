//! The configuration of a simulation, grouped the way the model is (Fig. 1 of the paper, read as
//! a block diagram): per-system plants and costs, the uplink, the scheduler, the predictors, the
//! controllers, the communication cost and the run. Each group validates itself and names the
//! parameter in its errors; `SimConfig::validate` adds the checks that span groups.
//!
//! This module is the bottom floor of the simulator: the components (predictors, schedulers,
//! policies) and the slot loop read it; it imports only the kernels' own types, never a
//! component or the driver. The kinds are enums whose names live in one table each
//! (`named_kinds!`), so the bindings export them and Python never types them again.

use crate::arima::ArimaOrder;
use crate::channel::{ChannelKind, PowerPolicy};
pub use crate::draws::Injected;
use crate::error::{check_finite, check_nonnegative, check_positive, one_of, Error, Result};
use crate::gpr::{GprHyper, Kernel, RefitBounds, REFIT_MAX_N};
use crate::network::Scorer;
use crate::policy::Policy;
use crate::wire::flat;
use serde::{Deserialize, Deserializer};

// --- The typed boundary ----------------------------------------------------------------------
//
// `SimConfig` deserializes (serde) from the nested mapping of `tailwncs.sim.build_config`, the
// one boundary between Python and the core (the bindings run it through pythonize). Field names
// are the Rust names; kinds are their names (`named_kinds!`); matrices are nested sequences,
// flattened row-major; a wrong shape or domain is left to `validate`, which names the parameter.

fn user_scheduler<'de, De: Deserializer<'de>>(
    de: De,
) -> std::result::Result<SchedulerKind, De::Error> {
    let name = String::deserialize(de)?;
    SchedulerKind::from_user_name(&name)
        .map_err(|_| crate::wire::unknown_name(&name, &SchedulerKind::selectable()))
}

fn refit<'de, De: Deserializer<'de>>(de: De) -> std::result::Result<bool, De::Error> {
    Ok(GprRefit::deserialize(de)? == GprRefit::PerSlot)
}

/// A plant on the wire: `{"model": <PlantModel>, ..its parameters}`: `alpha`, `b` for the
/// mountain car; `gravity`, `masscart`, `masspole`, `length`, `dt` for the cart-pole; `gravity`,
/// `mass`, `length`, `damping`, `dt` for the pendulum (a parameter not given is the plant's
/// default, `CartPole::default()` / `Pendulum::default()`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantWire {
    model: PlantModel,
    #[serde(default)]
    alpha: f64,
    #[serde(default)]
    b: f64,
    gravity: Option<f64>,
    masscart: Option<f64>,
    masspole: Option<f64>,
    mass: Option<f64>,
    length: Option<f64>,
    damping: Option<f64>,
    dt: Option<f64>,
}

impl TryFrom<PlantWire> for PlantKind {
    type Error = String;

    /// A parameter given for a plant that has no such parameter is refused (it would be
    /// ignored); one not given is the plant's default.
    fn try_from(w: PlantWire) -> std::result::Result<Self, String> {
        let own: &[&str] = match w.model {
            PlantModel::Linear | PlantModel::MountainCar => &[],
            PlantModel::CartPole => &["gravity", "masscart", "masspole", "length", "dt"],
            PlantModel::Pendulum => &["gravity", "mass", "length", "damping", "dt"],
        };
        for (name, v) in [
            ("gravity", w.gravity),
            ("masscart", w.masscart),
            ("masspole", w.masspole),
            ("mass", w.mass),
            ("length", w.length),
            ("damping", w.damping),
            ("dt", w.dt),
        ] {
            if v.is_some() && !own.contains(&name) {
                // serde's own wording, which `wire::boundary_error` turns into an error naming
                // `systems[m].plant.<name>`.
                let fields = ["model"]
                    .iter()
                    .chain(if own.is_empty() {
                        &["alpha", "b"][..]
                    } else {
                        own
                    })
                    .map(|f| format!("`{f}`"))
                    .collect::<Vec<_>>()
                    .join(", ");
                return Err(format!(
                    "unknown field `{name}`, expected one of {fields} for the plant {:?}",
                    w.model.name()
                ));
            }
        }
        Ok(match w.model {
            PlantModel::CartPole => {
                let d = CartPole::default();
                PlantKind::CartPole(CartPole {
                    gravity: w.gravity.unwrap_or(d.gravity),
                    masscart: w.masscart.unwrap_or(d.masscart),
                    masspole: w.masspole.unwrap_or(d.masspole),
                    length: w.length.unwrap_or(d.length),
                    dt: w.dt.unwrap_or(d.dt),
                })
            }
            PlantModel::Pendulum => {
                let d = Pendulum::default();
                PlantKind::Pendulum(Pendulum {
                    gravity: w.gravity.unwrap_or(d.gravity),
                    mass: w.mass.unwrap_or(d.mass),
                    length: w.length.unwrap_or(d.length),
                    damping: w.damping.unwrap_or(d.damping),
                    dt: w.dt.unwrap_or(d.dt),
                })
            }
            model => PlantKind::new(model, w.alpha, w.b),
        })
    }
}

/// A power policy on the wire: `{"kind": <PowerKind>, "p_mw": ..}`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PowerWire {
    kind: crate::channel::PowerKind,
    #[serde(default)]
    p_mw: f64,
}

fn power<'de, De: Deserializer<'de>>(de: De) -> std::result::Result<PowerPolicy, De::Error> {
    let w = PowerWire::deserialize(de)?;
    Ok(PowerPolicy::new(w.kind, w.p_mw))
}

// --- Limits ----------------------------------------------------------------------------------

/// Most sub-channels of the uplink.
pub const CHANNEL_LIMIT: usize = 64;
/// Largest look-ahead of the value of information (its cost is linear in H per system and slot).
pub const VOI_HORIZON_LIMIT: usize = 1000;
/// Most shadow predictors of one call.
pub const SHADOW_LIMIT: usize = 16;
/// Age bins of the prediction-error accumulator (the last bin holds every older age).
pub const AGE_BINS: usize = 30;
/// Memory the outputs and recorded trajectories of one call may take (the machines have 24 GiB).
pub const MEMORY_LIMIT_BYTES: u128 = 8 << 30;
/// Plant-slots (runs x M x K) one call may simulate: about two days at 5 M plant-slots/s.
pub const PLANT_SLOT_LIMIT: u128 = 1_000_000_000_000;
/// Worker threads one call may start.
pub const THREAD_LIMIT: usize = 1024;
/// State dimensions D and action dimensions N the core is compiled for.
pub const MAX_STATE_DIM: usize = 4;
pub const MAX_ACTION_DIM: usize = 2;

/// Every limit by name (exported to Python as `tailwncs.limits()`).
pub fn limits() -> Vec<(&'static str, u128)> {
    vec![
        ("channels", CHANNEL_LIMIT as u128),
        ("voi_horizon", VOI_HORIZON_LIMIT as u128),
        ("shadow_predictors", SHADOW_LIMIT as u128),
        ("age_bins", AGE_BINS as u128),
        ("memory_bytes", MEMORY_LIMIT_BYTES),
        ("plant_slots", PLANT_SLOT_LIMIT),
        ("threads", THREAD_LIMIT as u128),
        ("state_dim", MAX_STATE_DIM as u128),
        ("action_dim", MAX_ACTION_DIM as u128),
    ]
}

// --- The kinds -------------------------------------------------------------------------------

named_kinds! {
    /// The plant of a system (its `A`, `B` are the model the predictors and bounds use; for the
    /// nonlinear plants their Jacobian linearization at the equilibrium).
    pub enum PlantModel ("plant") {
        /// x' = A x + B u + w (eq. 1).
        Linear = "linear",
        /// Mountain car in deviation coordinates x = [delta, v] (docs/design.md, "Plants"):
        /// v' = v + u + alpha sin(b delta) + w_2, delta' = delta + v' + w_1.
        MountainCar = "mountain_car",
        /// Gymnasium's `CartPole-v1` (Barto, Sutton & Anderson 1983, as corrected by Florian
        /// 2007), x = [cart position, cart velocity, pole angle from upright, angular velocity],
        /// u = the force on the cart, one explicit Euler step per slot, then x' += w.
        CartPole = "cart_pole",
        /// A point-mass pendulum, x = [angle from upright, angular velocity], u = the torque:
        /// theta'' = (g / l) sin(theta) - damping theta' + u / (m l^2), one explicit Euler step
        /// per slot, then x' += w.
        Pendulum = "pendulum",
    }
}

/// The cart-pole's parameters (SI units), gymnasium's `CartPole-v1` by default: its
/// `gravity`, `masscart`, `masspole`, `length` (half the pole's length, as there) and `tau` as
/// `dt`, the slot length. Its dynamics are in plant.rs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartPole {
    pub gravity: f64,
    pub masscart: f64,
    pub masspole: f64,
    pub length: f64,
    pub dt: f64,
}

impl Default for CartPole {
    fn default() -> Self {
        CartPole {
            gravity: 9.8,
            masscart: 1.0,
            masspole: 0.1,
            length: 0.5,
            dt: 0.02,
        }
    }
}

/// The simple pendulum's parameters: gymnasium's `Pendulum-v1` values by default (g = 10,
/// m = 1, l = 1, dt = 0.05; its rod's dynamics are not these, docs/own_plant.md), no damping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    pub gravity: f64,
    pub mass: f64,
    pub length: f64,
    /// Viscous damping coefficient (1/time): theta'' gets -damping theta'.
    pub damping: f64,
    pub dt: f64,
}

impl Default for Pendulum {
    fn default() -> Self {
        Pendulum {
            gravity: 10.0,
            mass: 1.0,
            length: 1.0,
            damping: 0.0,
            dt: 0.05,
        }
    }
}

/// A plant with its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(try_from = "PlantWire")]
pub enum PlantKind {
    Linear,
    MountainCar { alpha: f64, b: f64 },
    CartPole(CartPole),
    Pendulum(Pendulum),
}

impl PlantKind {
    /// The plant of `model` with the mountain car's gravity `alpha` and frequency `b`; the
    /// cart-pole and the pendulum with their default parameters.
    pub fn new(model: PlantModel, alpha: f64, b: f64) -> Self {
        match model {
            PlantModel::Linear => PlantKind::Linear,
            PlantModel::MountainCar => PlantKind::MountainCar { alpha, b },
            PlantModel::CartPole => PlantKind::CartPole(CartPole::default()),
            PlantModel::Pendulum => PlantKind::Pendulum(Pendulum::default()),
        }
    }

    /// The model's name.
    pub fn model(&self) -> PlantModel {
        match self {
            PlantKind::Linear => PlantModel::Linear,
            PlantKind::MountainCar { .. } => PlantModel::MountainCar,
            PlantKind::CartPole(_) => PlantModel::CartPole,
            PlantKind::Pendulum(_) => PlantModel::Pendulum,
        }
    }

    /// The plant in words, for errors.
    pub fn label(&self) -> &'static str {
        match self {
            PlantKind::Linear => "a linear plant",
            PlantKind::MountainCar { .. } => "the mountain car",
            PlantKind::CartPole(_) => "the cart-pole",
            PlantKind::Pendulum(_) => "the pendulum",
        }
    }

    /// The (D, N) the nonlinear plants are defined for (None: any, a linear plant).
    pub fn dims(&self) -> Option<(usize, usize)> {
        match self {
            PlantKind::Linear => None,
            PlantKind::MountainCar { .. } | PlantKind::Pendulum(_) => Some((2, 1)),
            PlantKind::CartPole(_) => Some((4, 1)),
        }
    }

    /// The parameters' domains, each error naming `{prefix}{parameter}`: masses, lengths and
    /// the step strictly positive, gravity finite, damping >= 0 (negative damping would feed
    /// energy in, which is not a pendulum).
    pub fn validate_params(&self, prefix: &str) -> Result<()> {
        let p = |name: &str| format!("{prefix}{name}");
        match *self {
            PlantKind::Linear => Ok(()),
            PlantKind::MountainCar { alpha, b } => check_finite(&p("alpha"), [alpha, b].iter()),
            PlantKind::CartPole(c) => {
                check_finite(&p("gravity"), [c.gravity].iter())?;
                check_positive(&p("masscart"), c.masscart)?;
                check_positive(&p("masspole"), c.masspole)?;
                check_positive(&p("length"), c.length)?;
                check_positive(&p("dt"), c.dt)
            }
            PlantKind::Pendulum(q) => {
                check_finite(&p("gravity"), [q.gravity].iter())?;
                check_positive(&p("mass"), q.mass)?;
                check_positive(&p("length"), q.length)?;
                check_nonnegative(&p("damping"), q.damping)?;
                check_positive(&p("dt"), q.dt)
            }
        }
    }
}

named_kinds! {
    /// The tail indicator f of the stability cost x^T Q x f (eq. 7-8).
    pub enum TailKind ("tail") {
        /// f = 1{any |x_d| > eta_d}.
        Any = "any",
        /// f = 1{|x_0| > eta_0}: the position only (the authors' RL reward).
        Position = "position",
        /// The authors' `cal_cost` (D = 2): f = 0 only when |x_0| <= eta_0 and the velocity lies
        /// in the band of width eta_1 pointing back to the origin (x_0 < 0 and 0 <= x_1 <= eta_1,
        /// or x_0 >= 0 and -eta_1 <= x_1 <= 0); f = 1 otherwise.
        Directional = "directional",
    }
}

macro_rules! declare_scheduler_kind {
    ($($variant:ident $module:ident :: $ty:ident $name:literal,)+) => {
        named_kinds! {
            /// The uplink schedulers (scheduler/, one file each; the table is `schedulers!`).
            /// `External` takes rankings written by the scheduling environment (sched_env.rs),
            /// never by `simulate`.
            pub enum SchedulerKind ("scheduler") {
                $($variant = $name,)+
            }
        }
    };
}
schedulers!(declare_scheduler_kind);

impl SchedulerKind {
    /// The schedulers a simulation may be given (`external` is the scheduling environment's).
    pub fn selectable() -> Vec<&'static str> {
        Self::ALL
            .iter()
            .filter(|k| **k != SchedulerKind::External)
            .map(|k| k.name())
            .collect()
    }

    /// The scheduler a simulation is given by name: `external` is refused like an unknown name.
    pub fn from_user_name(name: &str) -> Result<Self> {
        match Self::from_name(name) {
            Ok(SchedulerKind::External) | Err(_) => Err(Error::unknown(
                Self::PARAM,
                one_of(&Self::selectable()),
                format!("{name:?}"),
            )),
            Ok(k) => Ok(k),
        }
    }
}

macro_rules! declare_predictor_kind {
    ($($variant:ident $module:ident :: $ty:ident $name:literal,)+) => {
        named_kinds! {
            /// The predictors (predictor/, one file each; the table is `predictors!`): the
            /// controllers' (`PredictorConfig::kind`) or a shadow's (`PredictorConfig::shadows`:
            /// it predicts every slot and learns from the loop's receptions and applied actions,
            /// and its own predictions in between, but no controller acts on it, so its error
            /// measures the predictor on the loop's data).
            pub enum PredictorKind ("predictor") {
                $($variant = $name,)+
            }
        }
    };
}
predictors!(declare_predictor_kind);

named_kinds! {
    /// What the ARIMA predictor fits (docs/model.md decision 26).
    pub enum ArimaData ("arima_data") {
        /// The last `arima_window` entries of the controller's own per-slot series.
        Series = "series",
        /// `RRARIMATail.py` / `RRARIMALQR.py` as published: before slot 55 each dimension's whole
        /// row of K + 1 entries (the series so far, zeros for the slots not yet simulated); from
        /// slot 55 one window for every dimension, the last dimension's entries k, k-1, ..., k-49
        /// (a stale loop index), newest first, the first of them (slot k, not yet filled) 0.
        AsPublished = "as_published",
    }
}

named_kinds! {
    /// The state estimate of a reception (docs/model.md decision 26).
    pub enum ReceiverKind ("receiver") {
        /// The MMSE receiver of eq. (4)-(5) in real-composite form, noise variance N0/2 per real
        /// dimension.
        Mmse = "mmse",
        /// The authors' scripts: x = Re(sqrt(p) S H^T (p H S H^T + N0 I)^-1 y) with the transpose
        /// where the conjugate transpose belongs, y = sqrt(p) H x + n and n real with standard
        /// deviation N0/2 (`normal(0, Noise_var_u / 2)` takes a standard deviation).
        AsPublished = "as_published",
    }
}

named_kinds! {
    /// What the GP is trained on.
    pub enum GprData ("gpr_data") {
        /// The last `window` successful receptions (time, x_tilde).
        Receptions = "receptions",
        /// The last `window` entries of the per-slot series of used states (the received
        /// estimate, else the controller's own prediction), leaving out the newest `lag` entries.
        Series = "series",
    }
}

named_kinds! {
    /// What the GP models.
    pub enum GprTarget ("gpr_target") {
        /// The state itself (the paper).
        State = "state",
        /// The residuals of the controller's model rollout (predictor/residual.rs).
        Residual = "residual",
    }
}

named_kinds! {
    /// Whether the GP's hyperparameters are fixed or refit by maximum likelihood.
    pub enum GprRefit ("gpr_hyper") {
        Fixed = "fixed",
        /// Refit (h, l) whenever the training window changes.
        PerSlot = "per-slot",
    }
}

/// Every table of names (exported to Python as `tailwncs.names()`).
pub fn names() -> Vec<(&'static str, Vec<&'static str>)> {
    vec![
        ("scheduler", SchedulerKind::selectable()),
        ("predictor", PredictorKind::NAMES.to_vec()),
        ("plant", PlantModel::NAMES.to_vec()),
        ("tail", TailKind::NAMES.to_vec()),
        ("arima_data", ArimaData::NAMES.to_vec()),
        ("receiver", ReceiverKind::NAMES.to_vec()),
        ("gpr_data", GprData::NAMES.to_vec()),
        ("gpr_target", GprTarget::NAMES.to_vec()),
        ("gpr_hyper", GprRefit::NAMES.to_vec()),
        ("gpr_kernel", Kernel::NAMES.to_vec()),
        ("channel", ChannelKind::NAMES.to_vec()),
        ("power", crate::channel::PowerKind::NAMES.to_vec()),
        (
            "observation",
            crate::observation::PolicyInput::NAMES.to_vec(),
        ),
        ("activation", crate::network::Activation::NAMES.to_vec()),
        ("policy_kind", crate::policy::PolicyKind::NAMES.to_vec()),
    ]
}

fn invalid(param: &str, expected: impl Into<String>, got: impl Into<String>) -> Error {
    Error::invalid(param, expected, got)
}

// --- Plants and costs, per system ------------------------------------------------------------

/// One control system of the fleet: its plant and its cost weights. Matrices are row-major.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemSpec {
    pub plant: PlantKind,
    /// D x D; for a nonlinear plant its Jacobian at the equilibrium (used by predictors and bounds).
    #[serde(deserialize_with = "flat")]
    pub a: Vec<f64>,
    /// D x N.
    #[serde(deserialize_with = "flat")]
    pub b: Vec<f64>,
    /// Plant-noise covariance W, D x D.
    #[serde(deserialize_with = "flat")]
    pub w: Vec<f64>,
    /// A factor L with L L^T = W (D x D), so that w = L z for standard normal z.
    #[serde(deserialize_with = "flat")]
    pub w_factor: Vec<f64>,
    #[serde(deserialize_with = "flat")]
    pub q: Vec<f64>,
    /// Control weight Y, N x N.
    #[serde(deserialize_with = "flat")]
    pub y: Vec<f64>,
    /// Tail thresholds eta (D); all zeros gives the classic LQR cost.
    #[serde(deserialize_with = "flat")]
    pub eta: Vec<f64>,
    pub tail: TailKind,
    #[serde(deserialize_with = "flat")]
    pub x0: Vec<f64>,
    /// Index into `ControlConfig::policies`.
    pub policy: usize,
    /// Mean channel power gain of the system's uplink (linear; 1: the paper's channel), e.g.
    /// 10^(-path loss / 10): its sensor's distance from the base station.
    #[serde(default = "unit")]
    pub gain: f64,
}

fn unit() -> f64 {
    1.0
}

impl SystemSpec {
    /// Shapes and domains of system `m` with D states, N actions and `policies` policies.
    pub fn validate(&self, m: usize, d: usize, n: usize, policies: usize) -> Result<()> {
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
        sz("A", &self.a, d * d)?;
        sz("B", &self.b, d * n)?;
        sz("W", &self.w, d * d)?;
        sz("W_factor", &self.w_factor, d * d)?;
        sz("Q", &self.q, d * d)?;
        sz("Y", &self.y, n * n)?;
        sz("eta", &self.eta, d)?;
        sz("x0", &self.x0, d)?;
        if self.tail == TailKind::Directional && d != 2 {
            return Err(invalid(
                &format!("systems[{m}].tail"),
                "D = 2 (position, velocity) for the directional tail indicator",
                format!("D = {d}"),
            ));
        }
        if !(self.gain.is_finite() && self.gain > 0.0) {
            return Err(invalid(
                &format!("systems[{m}].gain"),
                "a finite mean channel power gain > 0",
                format!("{}", self.gain),
            ));
        }
        if self.policy >= policies {
            return Err(invalid(
                &format!("systems[{m}].policy"),
                format!("an index < {policies}"),
                format!("{}", self.policy),
            ));
        }
        if let Some((pd, pn)) = self.plant.dims() {
            if (d, n) != (pd, pn) {
                return Err(invalid(
                    &format!("systems[{m}].plant"),
                    format!("D = {pd}, N = {pn} for {}", self.plant.label()),
                    format!("D = {d}, N = {n}"),
                ));
            }
        }
        self.plant.validate_params(&format!("systems[{m}]."))?;
        Ok(())
    }
}

// --- The uplink ------------------------------------------------------------------------------

/// The wireless uplink (eq. 2-5): fading, power, the SNR threshold and the receiver.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelConfig {
    pub kind: ChannelKind,
    /// Orthogonal sub-channels C of the uplink, each with its own fading per system: at most C
    /// systems transmit per slot (C = 1: the paper's uplink).
    pub channels: usize,
    #[serde(deserialize_with = "power")]
    pub power: PowerPolicy,
    pub p_max_mw: f64,
    /// Receiver noise power N0 (the plant noise is each system's W).
    pub n0: f64,
    pub bandwidth: f64,
    /// Linear SNR threshold gamma_0.
    pub gamma0: f64,
    /// Observation matrix Omega, D x D.
    #[serde(deserialize_with = "flat")]
    pub omega_obs: Vec<f64>,
    /// Prior covariance S of the MMSE receiver, D x D.
    #[serde(deserialize_with = "flat")]
    pub s_prior: Vec<f64>,
    pub receiver: ReceiverKind,
    /// Correlation rho in [0, 1) of each fading coefficient from slot to slot (first-order
    /// Gauss-Markov; 0: i.i.d. block fading).
    #[serde(default)]
    pub fading_rho: f64,
}

impl ChannelConfig {
    /// The probability that a system of mean channel power gain `gain` can reach gamma_0 in a slot
    /// on at least one of its `channels` sub-channels: its success probability given the CSI, since an
    /// eligible system that transmits is received (docs/model.md decision 30). ||H||_F^2 / gain is
    /// Gamma(D^2, 1) for the complex channel (D^2 exponentials) and chi-square with D^2 degrees for
    /// the real one, so one channel reaches gamma_0 with Q(k, t / theta), t = gamma_0 N0 omega / p
    /// (p the fixed power, or P_max under truncated inversion), and C independent channels with
    /// 1 - (1 - q)^C. Correlated fading (rho > 0) keeps these marginals.
    pub fn success_probability(&self, d: usize, gain: f64) -> f64 {
        let ch = self;
        let p = match ch.power {
            PowerPolicy::Fixed { p_mw } => p_mw,
            PowerPolicy::Inversion => ch.p_max_mw,
        };
        let t = ch.gamma0 * ch.n0 * ch.bandwidth / (p * gain);
        let q = match ch.kind {
            ChannelKind::Complex => crate::channel::upper_gamma_regularized(2 * d * d, t),
            ChannelKind::Real => crate::channel::upper_gamma_regularized(d * d, 0.5 * t),
        };
        if !q.is_finite() {
            0.0
        } else if ch.channels == 1 {
            q
        } else {
            1.0 - (1.0 - q).powi(ch.channels as i32)
        }
    }

    pub fn validate(&self, d: usize) -> Result<()> {
        for (name, v) in [
            ("p_max", self.p_max_mw),
            ("n0", self.n0),
            ("bandwidth", self.bandwidth),
            ("gamma0", self.gamma0),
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
        if !(1..=CHANNEL_LIMIT).contains(&self.channels) {
            return Err(invalid(
                "channels",
                format!("1 <= C <= {CHANNEL_LIMIT} sub-channels"),
                format!("{}", self.channels),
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
        if !(0.0..1.0).contains(&self.fading_rho) {
            return Err(invalid(
                "fading_rho",
                "0 <= rho < 1",
                format!("{}", self.fading_rho),
            ));
        }
        if self.s_prior.len() != d * d {
            return Err(invalid(
                "S",
                format!("{d} x {d} values"),
                format!("{}", self.s_prior.len()),
            ));
        }
        Ok(())
    }
}

// --- The scheduler ---------------------------------------------------------------------------

/// The scheduler and the parameters of the rules that use them.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SchedulerConfig {
    #[serde(deserialize_with = "user_scheduler")]
    pub kind: SchedulerKind,
    /// The network of the `Learned` scheduler.
    #[serde(default)]
    pub scorer: Option<Scorer>,
    /// Penalty weight V of drift-plus-penalty (eq. 22, and `dpp`).
    pub v: f64,
    /// zeta of the stability bound (eq. 20-21).
    pub zeta: f64,
    /// Look-ahead H (slots) of the value of information (`voi`, `dpp`, `learned`).
    pub voi_horizon: usize,
    /// Time-average AoI budget per system and power budget of `dpp`.
    pub dpp_aoi_budget: f64,
    pub dpp_power_budget: f64,
    /// Every system's stability bound G_l (and, for the schedulers that price a reception, its
    /// gain) is the last system's, as `Proposed.py` and `LQR.py` compute it (`m_u_sup` and the
    /// gain read after their system loops).
    pub last_system_bound: bool,
    /// `whittle`, `voi` and `dpp` price each system's success probability, the chance that its
    /// channel reaches gamma_0 in a slot (`ChannelConfig::success_probability`; docs/model.md decision
    /// 30). Off: the rules of decisions 21-23, which take a scheduled eligible system as received
    /// and say nothing of how rarely a far sensor is eligible.
    #[serde(default)]
    pub loss_aware: bool,
}

impl SchedulerConfig {
    pub fn validate(&self) -> Result<()> {
        check_positive("v", self.v)?;
        if !(self.zeta > 0.0 && self.zeta <= 1.0) {
            return Err(invalid("zeta", "0 < zeta <= 1", format!("{}", self.zeta)));
        }
        if self.kind == SchedulerKind::Learned {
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
        check_positive("dpp_power_budget", self.dpp_power_budget)
    }
}

// --- The predictors --------------------------------------------------------------------------

/// Every option of the GPR predictor.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GprOptions {
    pub kernel: Kernel,
    /// Hyperparameters, or the first starting point of the refit (h, l) and its fixed s and noise.
    pub hyper: GprHyper,
    pub data: GprData,
    pub window: usize,
    pub lag: usize,
    /// Refit (h, l) by maximum likelihood each time the training window changes (on the wire
    /// a `GprRefit` name).
    #[serde(deserialize_with = "refit")]
    pub refit: bool,
    /// Random starting points of each refit besides `hyper` (uniform in the log box).
    pub restarts: usize,
    pub bounds: RefitBounds,
}

impl GprOptions {
    pub fn validate(&self) -> Result<()> {
        self.hyper.validate()?;
        if self.window == 0 {
            return Err(Error::invalid("gpr_window", "a window size >= 1", "0"));
        }
        if self.refit {
            self.bounds.validate()?;
            if self.window > REFIT_MAX_N {
                return Err(Error::invalid(
                    "gpr_window",
                    format!("<= {REFIT_MAX_N} with gpr_hyper = 'per-slot'"),
                    format!("{}", self.window),
                ));
            }
        }
        Ok(())
    }

    /// Uniform draws per refit event of one system: D x restarts x 2.
    pub fn restart_draws(&self, d: usize) -> usize {
        if self.refit {
            d * self.restarts * 2
        } else {
            0
        }
    }
}

/// The ARIMA predictor's model and data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArimaConfig {
    pub order: ArimaOrder,
    pub window: usize,
    pub data: ArimaData,
}

/// The controllers' predictor, its options, and the shadow predictors that watch the loop.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictorConfig {
    pub kind: PredictorKind,
    pub gpr: GprOptions,
    pub arima: ArimaConfig,
    /// Predictors that watch the loop without acting (equal-data prediction error).
    pub shadows: Vec<PredictorKind>,
}

impl PredictorConfig {
    pub fn validate(&self) -> Result<()> {
        if self.arima.window == 0 {
            return Err(invalid("arima_window", "a window size >= 1", "0"));
        }
        let used = |k: PredictorKind| self.kind == k || self.shadows.contains(&k);
        let arima_used = used(PredictorKind::Arima);
        if self.arima.window < self.arima.order.min_points() && arima_used {
            return Err(invalid(
                "arima_window",
                format!(
                    ">= p+d+q+2 = {} for the ARIMA order",
                    self.arima.order.min_points()
                ),
                format!("{}", self.arima.window),
            ));
        }
        self.gpr.validate()?;
        if used(PredictorKind::GprResidual)
            && (self.gpr.refit || self.gpr.data != GprData::Receptions)
        {
            return Err(Error::invalid(
                "gpr_target",
                "'residual' with gpr_hyper = 'fixed' and gpr_data = 'receptions' (the residuals are per reception)",
                "'residual'",
            ));
        }
        if self.shadows.len() > SHADOW_LIMIT {
            return Err(invalid(
                "shadow_predictors",
                format!("at most {SHADOW_LIMIT} predictors"),
                format!("{}", self.shadows.len()),
            ));
        }
        Ok(())
    }
}

// --- The controllers -------------------------------------------------------------------------

/// The controllers: their policies, the action box and scale, and the online gain fit (eq. 12).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    pub policies: Vec<Policy>,
    pub u_min: f64,
    pub u_max: f64,
    /// The applied action is action_scale x clip(policy output, u_min, u_max).
    pub action_scale: f64,
    /// (used state, action) pairs of the online fit of Phi (eq. 12).
    pub gain_window: usize,
}

impl ControlConfig {
    pub fn validate(&self, d: usize, n: usize) -> Result<()> {
        if self.policies.is_empty() {
            return Err(invalid("policies", "at least one policy", "none"));
        }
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
        check_positive("action_scale", self.action_scale)?;
        if self.u_min.is_nan() || self.u_max.is_nan() || self.u_min > self.u_max {
            return Err(invalid(
                "u_max",
                format!("u_max >= u_min = {}", self.u_min),
                format!("{}", self.u_max),
            ));
        }
        if self.gain_window == 0 {
            return Err(invalid("gain_window", "a window size >= 1", "0"));
        }
        Ok(())
    }
}

// --- Costs -----------------------------------------------------------------------------------

/// Weights of the communication cost psi_beta log(1 + mean beta) + psi_p log(1 + mean p_hat)
/// (eq. 11a); the control-aware scheduler's queues use them too.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommCost {
    pub psi_beta: f64,
    pub psi_p: f64,
}

impl CommCost {
    pub fn validate(&self) -> Result<()> {
        check_nonnegative("psi_beta", self.psi_beta)?;
        check_nonnegative("psi_p", self.psi_p)
    }
}

// --- The run ---------------------------------------------------------------------------------

/// How long, how many, from which seed, on how many threads, and what is recorded.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub horizon: usize,
    pub runs: usize,
    /// Global index of the first run of this call (a chunked call gives the same results).
    pub run_offset: u64,
    pub seed: u64,
    /// Worker threads (0: rayon's default). Results do not depend on it.
    pub threads: usize,
    /// Leading slots in which every controller observes its exact state and nobody transmits
    /// (the authors' "training samples"); the scheduler's queues start after them.
    pub warmup_slots: usize,
    /// |x_d| beyond it (or a non-finite state) stops the run as diverged.
    pub divergence_bound: f64,
    /// Global run indices whose trajectories are recorded.
    pub trajectory_runs: Vec<u64>,
    /// Pre-drawn numbers (tests feed the reference the same ones): arrays, not part of the wire
    /// mapping (the bindings take them beside it).
    #[serde(skip)]
    pub injected: Option<Injected>,
}

impl RunConfig {
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 {
            return Err(invalid("horizon", "K >= 1", "0"));
        }
        check_positive("divergence_bound", self.divergence_bound)
    }
}

// --- Everything ------------------------------------------------------------------------------

/// A whole simulation: D states and N actions for every system, then the groups.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    pub d: usize,
    pub n: usize,
    pub systems: Vec<SystemSpec>,
    pub channel: ChannelConfig,
    pub scheduler: SchedulerConfig,
    pub predictor: PredictorConfig,
    pub control: ControlConfig,
    pub comm: CommCost,
    pub run: RunConfig,
}

fn gib(bytes: u128) -> String {
    format!("{:.3} GiB", bytes as f64 / (1u128 << 30) as f64)
}

impl SimConfig {
    /// Checks every shape and domain; the simulation itself then cannot fail.
    pub fn validate(&self) -> Result<()> {
        let (d, n) = (self.d, self.n);
        if !(1..=MAX_STATE_DIM).contains(&d) || !(1..=MAX_ACTION_DIM).contains(&n) {
            return Err(invalid(
                "state/action dimension",
                format!("1 <= D <= {MAX_STATE_DIM} and 1 <= N <= {MAX_ACTION_DIM}"),
                format!("D = {d}, N = {n}"),
            ));
        }
        if self.systems.is_empty() {
            return Err(invalid("num_systems", "M >= 1", "0"));
        }
        self.run.validate()?;
        self.check_resources()?;
        self.control.validate(d, n)?;
        for (m, s) in self.systems.iter().enumerate() {
            s.validate(m, d, n, self.control.policies.len())?;
        }
        self.channel.validate(d)?;
        self.scheduler.validate()?;
        self.comm.validate()?;
        self.predictor.validate()?;
        self.check_injected()
    }

    /// Injected draws (tests feed the reference the same ones) have the call's shapes.
    fn check_injected(&self) -> Result<()> {
        let Some(inj) = &self.run.injected else {
            return Ok(());
        };
        let (d, n) = (self.d, self.n);
        let (r, k, m) = (self.run.runs, self.run.horizon, self.systems.len());
        let ch = &self.channel;
        let want = [
            ("injected.plant", inj.plant.len(), r * k * m * d),
            (
                "injected.channel",
                inj.channel.len(),
                r * k * m * ch.channels * ch.kind.normals_per_draw(d),
            ),
            (
                "injected.receiver",
                inj.receiver.len(),
                r * k * m * ch.kind.rows(d),
            ),
            ("injected.uniform", inj.uniform.len(), r * k * ch.channels),
            ("injected.policy", inj.policy.len(), r * k * m * n),
            (
                "injected.restarts",
                inj.restarts.len(),
                r * k * m * self.predictor.gpr.restart_draws(d),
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
        Ok(())
    }

    /// Sizes that drive memory and time, checked before anything is allocated (u128 arithmetic:
    /// no product can overflow).
    fn check_resources(&self) -> Result<()> {
        let run = &self.run;
        let (m, k, r) = (
            self.systems.len() as u128,
            run.horizon as u128,
            run.runs as u128,
        );
        let (d, n) = (self.d as u128, self.n as u128);
        if run.threads > THREAD_LIMIT {
            return Err(Error::resource(
                "threads",
                format!("{} threads", run.threads),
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
        let first = run.run_offset as u128;
        let recorded = run
            .trajectory_runs
            .iter()
            .filter(|&&i| (i as u128) >= first && (i as u128) < first + r)
            .count() as u128;
        // Per run: 5 per-system outputs and the prediction-error bins; per recorded run and slot:
        // x, x_used, u, aoi, power per system, and the schedule.
        let outputs = r * (5 * m + 2 * AGE_BINS as u128 + 8) * 8;
        let traj = recorded * k * (m * (2 * d + n + 2) * 8 + 9 * self.channel.channels as u128);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::PolicyKind;

    /// The paper's setting for M = 2 as `tailwncs.sim.build_config` writes it (V1 with a linear
    /// gain), in JSON: the same mapping the bindings deserialize.
    fn wire() -> serde_json::Value {
        let system = serde_json::json!({
            "plant": {"model": "mountain_car", "alpha": 0.0025, "b": 3.0},
            "a": [[1.0, 1.0], [0.0, 1.0]], "b": [[1.0], [1.0]],
            "w": [[1e-4, 0.0], [0.0, 1e-4]], "w_factor": [[1e-2, 0.0], [0.0, 1e-2]],
            "q": [[1.0, 0.0], [0.0, 1.0]], "y": [[1.0]], "eta": [0.1, 0.1],
            "tail": "any", "x0": [-1.5, 0.0], "policy": 0
        });
        serde_json::json!({
            "d": 2, "n": 1, "systems": [system.clone(), system],
            "channel": {"kind": "complex", "channels": 1, "power": {"kind": "fixed", "p_mw": 661.0},
                "p_max_mw": 1000.0, "n0": 1e-6, "bandwidth": 1e6, "gamma0": 100.0,
                "omega_obs": [[1.0, 0.0], [0.0, 1.0]], "s_prior": [[1.0, 0.0], [0.0, 1.0]],
                "receiver": "mmse"},
            "scheduler": {"kind": "round_robin", "scorer": null, "v": 1.0, "zeta": 0.9,
                "voi_horizon": 20, "dpp_aoi_budget": 2.0, "dpp_power_budget": 100.0,
                "last_system_bound": false},
            "predictor": {"kind": "gpr_residual",
                "gpr": {"kernel": "periodic", "hyper": {"h": 1.0, "l": 1.0, "s": 1.0, "noise": 0.01},
                    "data": "receptions", "window": 10, "lag": 0, "refit": "fixed", "restarts": 0,
                    "bounds": {"amp": [0.01, 100.0], "l": [0.01, 100.0]}},
                "arima": {"order": {"p": 1, "d": 0, "q": 0}, "window": 10, "data": "series"},
                "shadows": ["kalman"]},
            "control": {"policies": [{"kind": "linear", "K": [[0.5, 1.0]]}], "u_min": -1.0,
                "u_max": 1.0, "action_scale": 1.0, "gain_window": 10},
            "comm": {"psi_beta": 1.0, "psi_p": 0.0},
            "run": {"horizon": 10, "runs": 1, "run_offset": 0, "seed": 0, "threads": 1,
                "warmup_slots": 0, "divergence_bound": 1e6, "trajectory_runs": []}
        })
    }

    #[test]
    fn the_wire_mapping_deserializes_into_a_valid_config() {
        let cfg: SimConfig = serde_json::from_value(wire()).unwrap();
        cfg.validate().unwrap();
        assert_eq!(cfg.systems.len(), 2);
        assert_eq!(
            cfg.systems[0].plant,
            PlantKind::MountainCar {
                alpha: 0.0025,
                b: 3.0
            }
        );
        assert_eq!(cfg.systems[1].b, vec![1.0, 1.0]);
        assert_eq!(cfg.channel.power, PowerPolicy::Fixed { p_mw: 661.0 });
        assert_eq!(cfg.predictor.kind, PredictorKind::GprResidual);
        assert_eq!(cfg.predictor.shadows, vec![PredictorKind::Kalman]);
        assert!(!cfg.predictor.gpr.refit);
        assert_eq!(
            cfg.control.policies[0],
            Policy::Linear { k: vec![0.5, 1.0] }
        );
        assert!(cfg.run.injected.is_none());
    }

    #[test]
    fn the_wire_refuses_unknown_names_fields_and_the_external_scheduler() {
        let mut w = wire();
        w["scheduler"]["kind"] = "external".into();
        let e = serde_json::from_value::<SimConfig>(w)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(crate::wire::UNKNOWN_NAME) && e.contains("'round_robin'"),
            "{e}"
        );
        let mut w = wire();
        w["run"]["hrizon"] = 3.into();
        let e = serde_json::from_value::<SimConfig>(w)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `hrizon`"), "{e}");
        let mut w = wire();
        w["control"]["policies"][0] = serde_json::json!({"kind": "mlp", "layers": [
            {"weight": [[1.0, 2.0], [3.0]], "bias": [0.0, 0.0]}], "activation": "tanh",
            "squash": false, "out_scale": [1.0], "out_offset": [0.0]});
        let e = serde_json::from_value::<SimConfig>(w)
            .unwrap_err()
            .to_string();
        assert!(e.contains("rows of equal length"), "{e}");
    }

    #[test]
    fn every_policy_kind_is_a_wire_tag() {
        for name in PolicyKind::NAMES {
            let v = match *name {
                "zero" => serde_json::json!({"kind": "zero"}),
                "linear" => serde_json::json!({"kind": "linear", "K": [1.0]}),
                "gaussian" => serde_json::json!({"kind": "gaussian", "mean": [1.0], "std": [1.0]}),
                _ => serde_json::json!({"kind": name, "layers": [], "activation": "tanh",
                    "squash": false, "out_scale": [], "out_offset": []}),
            };
            let kind = match serde_json::from_value::<Policy>(v).unwrap() {
                Policy::Zero => PolicyKind::Zero,
                Policy::Linear { .. } => PolicyKind::Linear,
                Policy::Mlp(_) => PolicyKind::Mlp,
                Policy::Gaussian { .. } => PolicyKind::Gaussian,
            };
            assert_eq!(kind.name(), *name);
        }
    }

    /// A cart-pole and a pendulum on the wire: parameters given or defaulted, and each bad one
    /// (non-positive, NaN) or a wrong D / N named in the error.
    #[test]
    fn the_new_plants_deserialize_and_validate() {
        let p: PlantKind =
            serde_json::from_value(serde_json::json!({"model": "cart_pole", "masspole": 0.2}))
                .unwrap();
        assert_eq!(
            p,
            PlantKind::CartPole(CartPole {
                masspole: 0.2,
                ..CartPole::default()
            })
        );
        let p: PlantKind = serde_json::from_value(
            serde_json::json!({"model": "pendulum", "damping": 0.1, "dt": 0.01}),
        )
        .unwrap();
        assert_eq!(
            p,
            PlantKind::Pendulum(Pendulum {
                damping: 0.1,
                dt: 0.01,
                ..Pendulum::default()
            })
        );
        let e = serde_json::from_value::<PlantKind>(
            serde_json::json!({"model": "mountain_car", "alpha": 0.1, "masscart": 1.0}),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("unknown field `masscart`"), "{e}");
        let e = crate::wire::boundary_error("systems[0].plant", &e);
        assert!(
            matches!(&e, Error::InvalidInput { param, .. } if param == "systems[0].plant.masscart"),
            "{e}"
        );
        let mut w = wire();
        w["systems"][1]["plant"] = serde_json::json!({"model": "cart_pole"});
        let e = serde_json::from_value::<SimConfig>(w)
            .unwrap()
            .validate()
            .unwrap_err();
        assert_eq!(
            e,
            Error::invalid(
                "systems[1].plant",
                "D = 4, N = 1 for the cart-pole",
                "D = 2, N = 1"
            )
        );
        for (field, value, param) in [
            ("length", 0.0, "systems[0].length"),
            ("mass", -1.0, "systems[0].mass"),
            ("dt", f64::NAN, "systems[0].dt"),
            ("damping", -0.5, "systems[0].damping"),
            ("gravity", f64::INFINITY, "systems[0].gravity"),
        ] {
            let mut cfg: SimConfig = serde_json::from_value(wire()).unwrap();
            let mut q = Pendulum::default();
            match field {
                "length" => q.length = value,
                "mass" => q.mass = value,
                "dt" => q.dt = value,
                "damping" => q.damping = value,
                _ => q.gravity = value,
            }
            cfg.systems[0].plant = PlantKind::Pendulum(q);
            match cfg.validate() {
                Err(Error::InvalidInput { param: got, .. }) => assert_eq!(got, param),
                other => panic!("{field}: {other:?}"),
            }
        }
        let mut cfg: SimConfig = serde_json::from_value(wire()).unwrap();
        cfg.systems[0].plant = PlantKind::CartPole(CartPole {
            masscart: 0.0,
            ..CartPole::default()
        });
        cfg.d = 4;
        let e = cfg.systems[0].validate(0, 4, 1, 1);
        assert!(matches!(e, Err(Error::InvalidInput { ref param, .. }) if param == "systems[0].A"));
        let mut s = cfg.systems[0].clone();
        for (v, n) in [
            (&mut s.a, 16),
            (&mut s.w, 16),
            (&mut s.w_factor, 16),
            (&mut s.q, 16),
        ] {
            *v = vec![0.0; n];
        }
        s.b = vec![0.0; 4];
        s.eta = vec![0.1; 4];
        s.x0 = vec![0.0; 4];
        match s.validate(0, 4, 1, 1) {
            Err(Error::InvalidInput { param, .. }) => assert_eq!(param, "systems[0].masscart"),
            other => panic!("{other:?}"),
        }
    }
}
