//! Value of information (VoI): the eligible system whose reception now lowers the expected cost of
//! the next H slots the most transmits (docs/model.md, decision 21; after Ayan et al., "Age-of-
//! information vs. value-of-information scheduling for cellular networked control systems",
//! ICCPS 2019, and the maximum-error-first rule of Walsh, Ye and Bushnell's try-once-discard).
//!
//! The look-ahead is the linearized loop x' = A x + B u + w with u = -Phi x_used, where the
//! controller's information is not refreshed again within the H slots. From the base station's
//! view the state is x ~ N(x_hat, Psi). Not received, the controller acts on x_hat; received, on
//! the MMSE estimate x~ = x - e with e ~ N(0, V) independent of x~ ~ N(x_hat, Psi - V). With
//! Acl = A - B Phi and N_h = sum_{j<h} A^j W A^j^T, h slots ahead both branches have mean
//! Acl^h x_hat and the covariances
//!   not received: A^h Psi A^h^T + N_h,
//!   received:     Acl^h (Psi - V) Acl^h^T + A^h V A^h^T + N_h,
//! while the received branch's actions vary by Phi Acl^h (x~ - x_hat):
//! VoI = sum_{h=1..H} [c(h, not received) - c(h, received)] - sum_{h=0..H-1} tr(Phi^T Y Phi Acl^h (Psi - V) Acl^h^T).
//! The stage cost c is exact for the quadratic cost (eta = 0: mu^T Q mu + tr Q S, so the VoI is
//! linear in Psi - V) and, for the tail cost, the stated approximation sum_d Q_dd E[x_d^2 1{|x_d| > eta_d}]
//! over the Gaussian marginals (closed form below; off-diagonal weights and the joint indicator
//! are dropped).

use super::{top_by, want, Schedule, SlotView};
use crate::config::SimConfig;
use nalgebra::{SMatrix, SVector};

/// The VoI rule: the eligible system of largest `SlotView::loops.value` transmits (ties to the
/// lowest index; C of them on C sub-channels); a slot is never left idle while someone is
/// eligible (transmitting is free).
///
/// With `loss_aware` (docs/model.md decision 30) the value of system m is weighed by 1/p_m, its
/// success probability's inverse: a reception passed over now is next possible after a
/// Geometric(p_m) wait for a channel that reaches gamma_0, so deferring m costs about VoI_m / p_m
/// of slots of its value where deferring an always-reachable loop costs one (the known-CSI
/// Whittle index scales the same way against the blind one, whittle.rs).
pub struct Voi {
    pub horizon: usize,
    /// 1/p_m per system, with `loss_aware`.
    pub inv_success: Option<Vec<f64>>,
    scaled: Vec<f64>,
}

/// 1/p_m of every system of `cfg` if its scheduler is loss-aware (`ChannelConfig::success_probability`).
pub fn inverse_success(cfg: &SimConfig) -> Option<Vec<f64>> {
    cfg.scheduler.loss_aware.then(|| {
        cfg.systems
            .iter()
            .map(|s| 1.0 / cfg.channel.success_probability(cfg.d, s.gain))
            .collect()
    })
}

/// `value` weighed by `inv_success` into `scaled` (module docs); `value` itself without it.
pub fn weigh<'a>(value: &'a [f64], inv_success: Option<&[f64]>, scaled: &'a mut Vec<f64>) -> &'a [f64] {
    match inv_success {
        None => value,
        Some(w) => {
            scaled.clear();
            scaled.extend(value.iter().zip(w).map(|(v, w)| v * w));
            scaled
        }
    }
}

impl Schedule for Voi {
    fn from_config(cfg: &SimConfig) -> Self {
        Voi {
            horizon: cfg.scheduler.voi_horizon,
            inv_success: inverse_success(cfg),
            scaled: Vec::new(),
        }
    }

    fn pricing(&self) -> Option<usize> {
        Some(self.horizon)
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        let value = view.loops.map(|l| l.value.as_slice()).unwrap_or(&[]);
        let value = weigh(value, self.inv_success.as_deref(), &mut self.scaled);
        top_largest(value, view.eligible, want(view), out);
    }
}

/// Up to `count` eligible systems of largest score (ties to the lowest index; a NaN never wins).
pub fn top_largest(score: &[f64], eligible: &[bool], count: usize, out: &mut Vec<usize>) {
    top_by(score, eligible, count, out, |s, bs| s > bs || bs.is_nan());
}

/// Per-system constants of the look-ahead: A^h and N_h for h = 1..H.
#[derive(Debug, Clone)]
pub struct Lookahead<const D: usize> {
    pub a_pow: Vec<SMatrix<f64, D, D>>,
    pub noise: Vec<SMatrix<f64, D, D>>,
}

impl<const D: usize> Lookahead<D> {
    pub fn new(a: &SMatrix<f64, D, D>, w: &SMatrix<f64, D, D>, horizon: usize) -> Self {
        let mut a_pow = Vec::with_capacity(horizon);
        let mut noise = Vec::with_capacity(horizon);
        let (mut p, mut n) = (
            SMatrix::<f64, D, D>::identity(),
            SMatrix::<f64, D, D>::zeros(),
        );
        for _ in 0..horizon {
            // N_{h+1} = A N_h A^T + W, A^{h+1} = A A^h.
            n = a * n * a.transpose() + w;
            p = a * p;
            a_pow.push(p);
            noise.push(n);
        }
        Lookahead { a_pow, noise }
    }
}

/// The stage-cost weights of one system.
pub struct Weights<'a, const D: usize, const N: usize> {
    pub q: &'a SMatrix<f64, D, D>,
    pub y: &'a SMatrix<f64, N, N>,
    pub eta: &'a [f64],
}

/// E[x^2 1{|x| > eta}] for x ~ N(mu, s2): with s = sqrt(s2), a = (eta - mu)/s, b = (-eta - mu)/s,
/// (mu^2 + s2) (Qn(a) + Phi(b)) + s (phi(a) (mu + eta) - phi(b) (mu - eta)), Qn = 1 - Phi the
/// standard normal tail. s2 <= 0 is the point mass at mu.
pub fn tail_second_moment(mu: f64, s2: f64, eta: f64) -> f64 {
    if s2 <= 0.0 || s2.is_nan() {
        return if mu.abs() > eta { mu * mu } else { 0.0 };
    }
    let s = s2.sqrt();
    let a = (eta - mu) / s;
    let b = (-eta - mu) / s;
    let m2 = mu * mu + s2;
    m2 * (normal_sf(a) + normal_sf(-b))
        + s * (normal_pdf(a) * (mu + eta) - normal_pdf(b) * (mu - eta))
}

const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

#[inline]
fn normal_pdf(z: f64) -> f64 {
    INV_SQRT_2PI * (-0.5 * z * z).exp()
}

/// 1 - Phi(z) = erfc(z / sqrt 2) / 2.
#[inline]
fn normal_sf(z: f64) -> f64 {
    0.5 * erfc(z * std::f64::consts::FRAC_1_SQRT_2)
}

pub use crate::fastmath::erfc;

/// Expected stage cost of x ~ N(mu, S): mu^T Q mu + tr(Q S) for the quadratic cost (every
/// eta_d = 0), else sum_d Q_dd E[x_d^2 1{|x_d| > eta_d}].
fn stage<const D: usize>(
    q: &SMatrix<f64, D, D>,
    eta: &[f64],
    mu: &SVector<f64, D>,
    s: &SMatrix<f64, D, D>,
) -> f64 {
    let mut c = 0.0;
    for d in 0..D {
        c += q[(d, d)] * tail_second_moment(mu[d], s[(d, d)], eta[d]);
    }
    c
}

/// The VoI of one system (module docs): expected cost reduction over H = `look.a_pow.len()` slots.
#[allow(clippy::too_many_arguments)]
pub fn value<const D: usize, const N: usize>(
    look: &Lookahead<D>,
    a: &SMatrix<f64, D, D>,
    b: &SMatrix<f64, D, N>,
    phi: &SMatrix<f64, N, D>,
    wts: &Weights<'_, D, N>,
    x_hat: &SVector<f64, D>,
    psi: &SMatrix<f64, D, D>,
    v: &SMatrix<f64, D, D>,
) -> f64 {
    let a_cl = a - b * phi;
    let dpsi = psi - v;
    let k_u = phi.transpose() * wts.y * phi;
    let quadratic = wts.eta.iter().all(|&e| e == 0.0);
    let mut p = SMatrix::<f64, D, D>::identity();
    let mut val = 0.0;
    for (ah, nh) in look.a_pow.iter().zip(&look.noise) {
        let pd = p * dpsi * p.transpose();
        val -= (k_u * pd).trace();
        p = a_cl * p;
        let s_no = ah * psi * ah.transpose();
        let s_rx = p * dpsi * p.transpose() + ah * v * ah.transpose();
        if quadratic {
            val += (wts.q * (s_no - s_rx)).trace();
        } else {
            let mu = p * x_hat;
            val +=
                stage(wts.q, wts.eta, &mu, &(s_no + nh)) - stage(wts.q, wts.eta, &mu, &(s_rx + nh));
        }
    }
    val
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erfc_matches_known_values() {
        // erfc(0) = 1, erfc(1) = 0.157299207050285, erfc(-1) = 1.842700792949715.
        assert!((erfc(0.0) - 1.0).abs() < 1.2e-7);
        assert!((erfc(1.0) / 0.157_299_207_050_285 - 1.0).abs() < 1.2e-7);
        assert!((erfc(-1.0) - 1.842_700_792_949_715).abs() < 2.4e-7);
        assert!(erfc(30.0) >= 0.0 && erfc(30.0) < 1e-300);
    }

    #[test]
    fn tail_moment_limits() {
        // eta = 0: the whole second moment mu^2 + s2.
        assert!((tail_second_moment(0.3, 2.0, 0.0) - 2.09).abs() < 1e-6);
        // A point mass.
        assert_eq!(tail_second_moment(0.5, 0.0, 0.4), 0.25);
        assert_eq!(tail_second_moment(0.3, 0.0, 0.4), 0.0);
        // A far threshold: nothing left.
        assert!(tail_second_moment(0.0, 1.0, 40.0) < 1e-300);
    }

    #[test]
    fn quadratic_value_is_linear_in_the_covariance_gap() {
        // Scalar loop: A = 2, B = 1, Phi = 1.5 (Acl = 0.5), Q = 1, Y = 0, H = 1:
        // VoI = (A^2 - Acl^2)(Psi - V) = 3.75 (Psi - V).
        let a = SMatrix::<f64, 1, 1>::new(2.0);
        let b = SMatrix::<f64, 1, 1>::new(1.0);
        let phi = SMatrix::<f64, 1, 1>::new(1.5);
        let w = SMatrix::<f64, 1, 1>::new(0.1);
        let q = SMatrix::<f64, 1, 1>::new(1.0);
        let y = SMatrix::<f64, 1, 1>::new(0.0);
        let look = Lookahead::new(&a, &w, 1);
        let wts = Weights {
            q: &q,
            y: &y,
            eta: &[0.0],
        };
        let x = SVector::<f64, 1>::new(0.7);
        let val = value(
            &look,
            &a,
            &b,
            &phi,
            &wts,
            &x,
            &SMatrix::<f64, 1, 1>::new(2.0),
            &SMatrix::<f64, 1, 1>::new(0.4),
        );
        assert!((val - 3.75 * 1.6).abs() < 1e-12);
    }
}
