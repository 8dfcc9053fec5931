//! Uplink schedulers: round robin and the control-aware drift-plus-penalty rule (eq. 22), the
//! max-age and random baselines, and the rules that price a reception: value of information
//! (`voi`), the Whittle index of Gauss-Markov remote estimation (`whittle`) and drift-plus-penalty
//! with the control cost as penalty (`dpp`); a learned scorer (`learned`), and decisions
//! written from outside (`external`, the scheduling environment). The pure per-slot rules are here; one file per
//! scheduler wraps them behind one small interface: `choose(slot view, out)`, which ranks the
//! systems to transmit, and `update(outcome)`. The uplink has C orthogonal sub-channels; the
//! simulator's assignment stage gives the ranked systems their channels (slot.rs).

use crate::config::{SchedulerKind, SimConfig};

macro_rules! declare_schedulers {
    ($($variant:ident $module:ident :: $ty:ident $name:literal,)+) => {
        $(pub mod $module;)+

        /// The schedulers, dispatched statically (the table is `schedulers!` in lib.rs).
        pub enum Scheduler {
            $($variant($module::$ty),)+
        }

        impl Scheduler {
            /// The scheduler of a validated `cfg`, built by its own `Schedule::from_config`.
            pub fn from_config(cfg: &SimConfig) -> Self {
                match cfg.scheduler.kind {
                    $(SchedulerKind::$variant => {
                        Scheduler::$variant(<$module::$ty as Schedule>::from_config(cfg))
                    })+
                }
            }

            fn inner(&mut self) -> &mut dyn Schedule {
                match self {
                    $(Scheduler::$variant(s) => s,)+
                }
            }
        }
    };
}
schedulers!(declare_schedulers);

/// What the base station knows of every loop, for the schedulers that price a reception
/// (`Schedule::pricing` is `Some(H)`); filled by the simulator's pricing stage, never otherwise.
/// Per system, row-major: the prediction x_hat (D) and its covariance Psi (D x D), the covariance
/// V a reception would leave (D x D, the MMSE receiver at this slot's channel and power), the
/// closed-loop gain Phi of u ~ -Phi x (N x D, eq. 12), the cost weights Q (D x D) and Y (N x N),
/// and the value of information over H slots (voi.rs).
#[derive(Debug, Clone, Default)]
pub struct Loops {
    pub d: usize,
    pub n: usize,
    pub x_hat: Vec<f64>,
    pub psi: Vec<f64>,
    pub v: Vec<f64>,
    pub gain: Vec<f64>,
    pub q: Vec<f64>,
    pub y: Vec<f64>,
    pub value: Vec<f64>,
}

/// What a scheduler sees before choosing in slot `k`.
pub struct SlotView<'a> {
    pub k: usize,
    /// Orthogonal sub-channels C: at most C systems transmit in the slot.
    pub channels: usize,
    /// AoI of every system before this slot, beta(k-1).
    pub beta: &'a [f64],
    /// Normalized power each system would transmit with (on its best channel when C > 1).
    pub p_hat: &'a [f64],
    /// Whether each system can reach gamma_0 under its power policy (on some channel) (the CSI).
    pub eligible: &'a [bool],
    /// Each system's ||H||_F^2 on its best channel over its mean g D^2: this slot's channel
    /// relative to the system's own average (1 on average; the opportunistic rule's weight).
    pub rel_gain: &'a [f64],
    /// G_l(c_m) of every system, eq. (21); filled only for schedulers whose `needs_bound` is true.
    pub bound: &'a [f64],
    /// Predictions, covariances, gains and values; `Some` only for schedulers whose `pricing` is.
    pub loops: Option<&'a Loops>,
}

/// What happened in the slot.
pub struct Outcome<'a> {
    /// Whether each system transmitted, and the normalized power it used (0 if silent).
    pub sent: &'a [bool],
    pub p_sent: &'a [f64],
    /// Whether each system's transmission was received.
    pub received: &'a [bool],
    /// AoI of every system after this slot, beta(k).
    pub beta: &'a [f64],
    pub p_hat: &'a [f64],
    pub bound: &'a [f64],
}

/// The interface every scheduler implements.
pub trait Schedule {
    /// The scheduler of a validated `cfg` (its factory).
    fn from_config(cfg: &SimConfig) -> Self
    where
        Self: Sized;
    /// Whether `SlotView::bound` must be computed (it costs a Lyapunov solve per system).
    fn needs_bound(&self) -> bool {
        false
    }
    /// `Some(H)` if `SlotView::loops` must be filled, with values over a look-ahead of H slots.
    fn pricing(&self) -> Option<usize> {
        None
    }
    /// Whether the rule ignores the channel state: its picks transmit even where they cannot
    /// reach gamma_0 (and fail), rather than being passed over.
    fn blind(&self) -> bool {
        false
    }
    /// The systems to transmit, best first, pushed to `out` (empty on entry): a blind rule gives
    /// at most C; any other gives eligible candidates (at most `want(view)`), of which the
    /// uplink serves the first that have a free channel they can use. `uniform` draws the
    /// slot's next uniform.
    fn choose(
        &mut self,
        view: &SlotView<'_>,
        uniform: &mut dyn FnMut() -> f64,
        out: &mut Vec<usize>,
    );
    fn update(&mut self, _outcome: &Outcome<'_>) {}
}

/// How many candidates a channel-aware rule ranks: one on a single channel (an eligible system
/// can always use it), every system on C > 1 (a candidate may find its channels taken).
#[inline]
pub fn want(view: &SlotView<'_>) -> usize {
    if view.channels == 1 {
        1
    } else {
        view.beta.len()
    }
}

/// Up to `count` eligible systems in order of `better` (ties to the lowest index), by repeated
/// selection: with `count` = 1, the first eligible system no other beats.
pub fn top_by(
    score: &[f64],
    eligible: &[bool],
    count: usize,
    out: &mut Vec<usize>,
    better: impl Fn(f64, f64) -> bool,
) {
    // Systems without a score are not candidates.
    let eligible = &eligible[..eligible.len().min(score.len())];
    top_by_key(eligible, count, out, |i, j| better(score[i], score[j]));
}

/// Up to `count` eligible systems in order of `better(i, j)` (system i ranks before j; ties to
/// the lowest index), by repeated selection: `top_by` for orders that need more than a score.
pub fn top_by_key(
    eligible: &[bool],
    count: usize,
    out: &mut Vec<usize>,
    better: impl Fn(usize, usize) -> bool,
) {
    let mut taken = vec![false; eligible.len()];
    for &m in out.iter() {
        if let Some(t) = taken.get_mut(m) {
            *t = true;
        }
    }
    for _ in 0..count {
        let mut best: Option<usize> = None;
        for (m, &ok) in eligible.iter().enumerate() {
            if ok && !taken[m] && best.is_none_or(|b| better(m, b)) {
                best = Some(m);
            }
        }
        match best {
            Some(m) => {
                taken[m] = true;
                out.push(m);
            }
            None => break,
        }
    }
}

impl Scheduler {
    pub fn needs_bound(&mut self) -> bool {
        self.inner().needs_bound()
    }

    pub fn pricing(&mut self) -> Option<usize> {
        self.inner().pricing()
    }

    pub fn blind(&mut self) -> bool {
        self.inner().blind()
    }

    pub fn choose(
        &mut self,
        view: &SlotView<'_>,
        uniform: &mut dyn FnMut() -> f64,
        out: &mut Vec<usize>,
    ) {
        self.inner().choose(view, uniform, out)
    }

    pub fn update(&mut self, outcome: &Outcome<'_>) {
        self.inner().update(outcome)
    }
}

/// Virtual queues of one system: Q_B (AoI), Q_P (power), Q_C (stability).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Queues {
    pub qb: f64,
    pub qp: f64,
    pub qc: f64,
}

impl Queues {
    /// Initial queues (B_max, 1, 1) with B_max = K (docs/design.md, "Control-aware scheduler").
    pub fn initial(b_max: f64) -> Self {
        Queues {
            qb: b_max,
            qp: 1.0,
            qc: 1.0,
        }
    }
}

/// Lyapunov drift-plus-penalty parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaParams {
    pub v: f64,
    pub psi_beta: f64,
    pub psi_p: f64,
    pub b_max: f64,
}

/// Round robin: system k mod M transmits in slot k.
#[inline]
pub fn round_robin(k: usize, m: usize) -> usize {
    k % m
}

/// Per-system weight of eq. (22): w = Q_P p_hat - Q_C - Q_B beta(k-1).
#[inline]
pub fn ca_weight(q: &Queues, p_hat: f64, beta_prev: f64) -> f64 {
    q.qp * p_hat - q.qc - q.qb * beta_prev
}

/// Index of the smallest weight among eligible systems, if that weight is negative
/// (ties go to the lowest index).
pub fn ca_choose(weights: &[f64], eligible: &[bool]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (m, (&w, &ok)) in weights.iter().zip(eligible).enumerate() {
        if ok && best.is_none_or(|(_, bw)| w < bw) {
            best = Some((m, w));
        }
    }
    best.filter(|&(_, w)| w < 0.0).map(|(m, _)| m)
}

/// Up to `count` eligible systems of least negative weight, least first (ties to the lowest
/// index): with `count` = 1, `ca_choose`.
pub fn least_negative(weights: &[f64], eligible: &[bool], count: usize, out: &mut Vec<usize>) {
    top_by(weights, eligible, count, out, |a, b| a < b);
    while out
        .last()
        .is_some_and(|&m| weights[m] >= 0.0 || weights[m].is_nan())
    {
        out.pop();
    }
}

/// Largest AoI among eligible systems (ties to the lowest index).
pub fn max_age_choose(beta_prev: &[f64], eligible: &[bool]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (m, (&b, &ok)) in beta_prev.iter().zip(eligible).enumerate() {
        if ok && best.is_none_or(|(_, bb)| b > bb) {
            best = Some((m, b));
        }
    }
    best.map(|(m, _)| m)
}

/// Queue updates of one system after a slot, with auxiliary variables
/// gamma_B = clip((V psi_beta - Q_B)/Q_B, 1, B_max), gamma_P = clip((V psi_p - Q_P)/Q_P, 0, 1):
/// Q_B <- max(Q_B - gamma_B, 0) + beta(k), Q_P <- max(Q_P - gamma_P, 0) + a p_hat,
/// Q_C <- max(Q_C - xi, 0) + G_l(c).
pub fn ca_update(q: &mut Queues, prm: &CaParams, beta_now: f64, a_p_hat: f64, xi: f64, gl: f64) {
    let gb = aux(prm.v * prm.psi_beta, q.qb, 1.0, prm.b_max);
    let gp = aux(prm.v * prm.psi_p, q.qp, 0.0, 1.0);
    q.qb = (q.qb - gb).max(0.0) + beta_now;
    q.qp = (q.qp - gp).max(0.0) + a_p_hat;
    q.qc = (q.qc - xi).max(0.0) + gl;
}

/// clip((target - queue)/queue, lo, hi); an empty queue takes the upper bound. Written with
/// max/min rather than `clamp` so that hi < lo (or a NaN) cannot panic.
#[inline]
fn aux(target: f64, queue: f64, lo: f64, hi: f64) -> f64 {
    if queue <= 0.0 {
        hi
    } else {
        ((target - queue) / queue).max(lo).min(hi)
    }
}

/// One slot of the control-aware scheduler over M systems: chooses a system, then updates every
/// system's AoI and queues. A chosen system is eligible and therefore succeeds.
/// Returns the chosen index.
pub fn control_aware_step(
    queues: &mut [Queues],
    beta: &mut [f64],
    p_hat: &[f64],
    eligible: &[bool],
    gl: &[f64],
    weights: &mut [f64],
    prm: &CaParams,
) -> Option<usize> {
    for m in 0..queues.len() {
        weights[m] = ca_weight(&queues[m], p_hat[m], beta[m]);
    }
    let chosen = ca_choose(weights, eligible);
    for m in 0..queues.len() {
        let a = chosen == Some(m);
        beta[m] = if a { 1.0 } else { beta[m] + 1.0 };
        let ap = if a { p_hat[m] } else { 0.0 };
        let xi = if a { 1.0 } else { 0.0 };
        ca_update(&mut queues[m], prm, beta[m], ap, xi, gl[m]);
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choose_only_negative_and_eligible() {
        assert_eq!(ca_choose(&[-1.0, -3.0, 2.0], &[true, true, true]), Some(1));
        assert_eq!(ca_choose(&[-1.0, -3.0, 2.0], &[true, false, true]), Some(0));
        assert_eq!(ca_choose(&[1.0, 3.0], &[true, true]), None);
        assert_eq!(ca_choose(&[-1.0, -1.0], &[true, true]), Some(0));
        assert_eq!(
            max_age_choose(&[3.0, 5.0, 5.0], &[true, true, true]),
            Some(1)
        );
        assert_eq!(round_robin(7, 3), 1);
    }

    #[test]
    fn queues_follow_eq_22() {
        let prm = CaParams {
            v: 1000.0,
            psi_beta: 1.0,
            psi_p: 1.0,
            b_max: 100.0,
        };
        let mut q = Queues::initial(100.0);
        ca_update(&mut q, &prm, 1.0, 0.66, 1.0, 0.3);
        // gamma_B = clip((1000-100)/100, 1, 100) = 9; gamma_P = clip(999, 0, 1) = 1.
        assert_eq!(q.qb, 100.0 - 9.0 + 1.0);
        assert_eq!(q.qp, 0.0 + 0.66);
        assert_eq!(q.qc, 0.0 + 0.3);
    }
}
