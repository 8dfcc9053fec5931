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
use crate::fastmath::exp_neg;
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

/// The VoI of one system (module docs) as the formula reads, one step and one libm exp at a time:
/// the statement `value` is tested against (and benchmarked beside).
#[allow(clippy::too_many_arguments)]
pub fn value_direct<const D: usize, const N: usize>(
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

/// The scratch of `value`: the look-ahead's Gaussian marginals, laid out for one batched pass of
/// their tail moments, and each step's action term.
#[derive(Debug, Clone, Default)]
pub struct VoiScratch {
    mu: Vec<f64>,
    s2: Vec<f64>,
    eta: Vec<f64>,
    moment: Vec<f64>,
    action: Vec<f64>,
}

/// The VoI of one system (module docs): expected cost reduction over H = `look.a_pow.len()` slots.
///
/// The value of `value_direct`, computed in two passes (issue 31): the first walks the look-ahead
/// and writes the 2 H D Gaussian marginals (mean, variance, threshold) the tail cost needs; the
/// second takes all their tail moments in one branch-free loop (`tail_second_moments`, built for
/// AVX2 and AVX-512 as well) with `fastmath::exp_neg` for libm's exp. Only the diagonals of the covariances
/// are formed, each entry by the same products in the same order as the full product, and
/// P Delta P^T, which `value_direct` forms twice per step (as step h's received covariance and
/// step h + 1's action term), once; so with libm's exp (`value_with::<Libm>`) it equals
/// `value_direct` bit for bit (tested), and the shipped value differs from it only through exp_neg's
/// two ulp (the derived bound in the tests). The quadratic cost (every eta_d = 0) is
/// `value_direct`'s own pass: it takes no transcendental.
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
    scratch: &mut VoiScratch,
) -> f64 {
    value_with::<Fast, D, N>(look, a, b, phi, wts, x_hat, psi, v, scratch)
}

/// The exp that the tail moments take: libm's (`Libm`, `value_direct`'s) or `fastmath::exp_neg`
/// (`Fast`, what the simulator runs).
pub trait ExpKind {
    fn tail_second_moments(mu: &[f64], s2: &[f64], eta: &[f64], out: &mut [f64]);
}

/// libm's exp, one branching evaluation per moment: `value_direct`'s arithmetic.
pub struct Libm;

/// `fastmath::exp_neg`, batched and branch-free.
pub struct Fast;

impl ExpKind for Libm {
    fn tail_second_moments(mu: &[f64], s2: &[f64], eta: &[f64], out: &mut [f64]) {
        for (((o, &m), &s), &e) in out.iter_mut().zip(mu).zip(s2).zip(eta) {
            *o = tail_second_moment(m, s, e);
        }
    }
}

impl ExpKind for Fast {
    fn tail_second_moments(mu: &[f64], s2: &[f64], eta: &[f64], out: &mut [f64]) {
        tail_second_moments(mu, s2, eta, out);
    }
}

/// `value` with the exp of `E` (see `value`).
#[allow(clippy::too_many_arguments)]
pub fn value_with<E: ExpKind, const D: usize, const N: usize>(
    look: &Lookahead<D>,
    a: &SMatrix<f64, D, D>,
    b: &SMatrix<f64, D, N>,
    phi: &SMatrix<f64, N, D>,
    wts: &Weights<'_, D, N>,
    x_hat: &SVector<f64, D>,
    psi: &SMatrix<f64, D, D>,
    v: &SMatrix<f64, D, D>,
    scratch: &mut VoiScratch,
) -> f64 {
    if wts.eta.iter().all(|&e| e == 0.0) {
        return value_direct(look, a, b, phi, wts, x_hat, psi, v);
    }
    let a_cl = a - b * phi;
    let dpsi = psi - v;
    let k_u = phi.transpose() * wts.y * phi;
    let h_max = look.a_pow.len();
    let sc = scratch;
    for buf in [&mut sc.mu, &mut sc.s2, &mut sc.eta, &mut sc.moment] {
        buf.clear();
        buf.resize(2 * h_max * D, 0.0);
    }
    sc.action.clear();
    let mut p = SMatrix::<f64, D, D>::identity();
    // P_h Delta P_h^T: step h's action term, then (after P_h <- Acl P_h) its received covariance.
    let mut pd = p * dpsi * p.transpose();
    for (h, (ah, nh)) in look.a_pow.iter().zip(&look.noise).enumerate() {
        sc.action.push((k_u * pd).trace());
        p = a_cl * p;
        pd = p * dpsi * p.transpose();
        let mu = p * x_hat;
        for d in 0..D {
            // Entry (d, d) of A^h X A^h^T as the full product forms it: (A^h X)_{d,:} . A^h_{d,:}.
            // Each sum starts from its first product, as the product's does (no 0 + x).
            let diag = |x: &SMatrix<f64, D, D>| {
                let row = |k: usize| {
                    let mut r = ah[(d, 0)] * x[(0, k)];
                    for i in 1..D {
                        r += ah[(d, i)] * x[(i, k)];
                    }
                    r
                };
                let mut acc = row(0) * ah[(d, 0)];
                for k in 1..D {
                    acc += row(k) * ah[(d, k)];
                }
                acc
            };
            let i = (2 * h) * D + d;
            sc.mu[i] = mu[d];
            sc.s2[i] = diag(psi) + nh[(d, d)];
            sc.eta[i] = wts.eta[d];
            let j = i + D;
            sc.mu[j] = mu[d];
            sc.s2[j] = (pd[(d, d)] + diag(v)) + nh[(d, d)];
            sc.eta[j] = wts.eta[d];
        }
    }
    E::tail_second_moments(&sc.mu, &sc.s2, &sc.eta, &mut sc.moment);
    let mut val = 0.0;
    for h in 0..h_max {
        val -= sc.action[h];
        let (mut c_no, mut c_rx) = (0.0, 0.0);
        for d in 0..D {
            c_no += wts.q[(d, d)] * sc.moment[2 * h * D + d];
        }
        for d in 0..D {
            c_rx += wts.q[(d, d)] * sc.moment[(2 * h + 1) * D + d];
        }
        val += c_no - c_rx;
    }
    val
}

/// `tail_second_moment` of every (mu_i, s2_i, eta_i) into `out`, branch-free with
/// `fastmath::exp_neg` (within two ulp of libm's exp) so that the loop runs in SIMD lanes; the AVX2
/// and AVX-512 builds perform the same operations in the same order, so all give the same bits.
pub fn tail_second_moments(mu: &[f64], s2: &[f64], eta: &[f64], out: &mut [f64]) {
    tail_second_moments_with(tail_moments_level(), mu, s2, eta, out);
}

/// The build `tail_second_moments` takes: AVX-512 where the CPU has it (2.3x the AVX2 build's
/// throughput on the Zen 4 of benches/README.md: 32 registers hold the four polynomials' terms
/// that 16 spill), then AVX2, then portable; `TAILWNCS_SIMD` caps it.
pub fn tail_moments_level() -> crate::simd::Level {
    crate::simd::level_up_to(crate::simd::Level::Avx512)
}

/// `tail_second_moments` on the build for `level` (the portable one where the CPU lacks it), for
/// benchmarks and tests: every build gives the same bits.
pub fn tail_second_moments_with(
    level: crate::simd::Level,
    mu: &[f64],
    s2: &[f64],
    eta: &[f64],
    out: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if level.available() {
        use crate::simd::Level;
        match level {
            // SAFETY: the CPU has the features (`available`).
            Level::Avx512 => return unsafe { tail_second_moments_avx512(mu, s2, eta, out) },
            Level::Avx2 => return unsafe { tail_second_moments_avx2(mu, s2, eta, out) },
            Level::Portable => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = level;
    tail_second_moments_portable(mu, s2, eta, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn tail_second_moments_avx512(mu: &[f64], s2: &[f64], eta: &[f64], out: &mut [f64]) {
    tail_second_moments_portable(mu, s2, eta, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn tail_second_moments_avx2(mu: &[f64], s2: &[f64], eta: &[f64], out: &mut [f64]) {
    tail_second_moments_portable(mu, s2, eta, out);
}

#[inline(always)]
fn tail_second_moments_portable(mu: &[f64], s2: &[f64], eta: &[f64], out: &mut [f64]) {
    let n = out.len().min(mu.len()).min(s2.len()).min(eta.len());
    let (mu, s2, eta, out) = (&mu[..n], &s2[..n], &eta[..n], &mut out[..n]);
    for i in 0..n {
        out[i] = tail_second_moment_lane(mu[i], s2[i], eta[i]);
    }
}

/// `tail_second_moment` with every branch computed and one selected (see `tail_second_moments`).
#[inline(always)]
fn tail_second_moment_lane(mu: f64, s2: f64, eta: f64) -> f64 {
    let s = s2.sqrt();
    let a = (eta - mu) / s;
    let b = (-eta - mu) / s;
    let m2 = mu * mu + s2;
    let sf = |z: f64| 0.5 * erfc_lane(z * std::f64::consts::FRAC_1_SQRT_2);
    let pdf = |z: f64| INV_SQRT_2PI * exp_neg(-0.5 * z * z);
    let spread = m2 * (sf(a) + sf(-b)) + s * (pdf(a) * (mu + eta) - pdf(b) * (mu - eta));
    let point = if mu.abs() > eta { mu * mu } else { 0.0 };
    // `!(s2 > 0)`: s2 <= 0 or NaN, the point mass (`tail_second_moment`).
    if s2 > 0.0 {
        spread
    } else {
        point
    }
}

/// `fastmath::erfc` with exp_neg for libm's exp (`fastmath::erfc_with`).
#[inline(always)]
fn erfc_lane(x: f64) -> f64 {
    crate::fastmath::erfc_with(x, exp_neg)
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
        let val = value_direct(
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

    /// A small deterministic generator for the randomized tests (uniform in [-1, 1)).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 11) as f64) / (1u64 << 52) as f64 - 1.0
        }
        fn psd<const D: usize>(&mut self, scale: f64) -> SMatrix<f64, D, D> {
            let g = SMatrix::<f64, D, D>::from_fn(|_, _| self.next());
            (g * g.transpose()) * scale + SMatrix::<f64, D, D>::identity() * 1e-3
        }
    }

    struct Case<const D: usize, const N: usize> {
        a: SMatrix<f64, D, D>,
        b: SMatrix<f64, D, N>,
        phi: SMatrix<f64, N, D>,
        q: SMatrix<f64, D, D>,
        y: SMatrix<f64, N, N>,
        eta: Vec<f64>,
        x: SVector<f64, D>,
        psi: SMatrix<f64, D, D>,
        v: SMatrix<f64, D, D>,
        look: Lookahead<D>,
    }

    fn case<const D: usize, const N: usize>(r: &mut Lcg, h: usize) -> Case<D, N> {
        let a = SMatrix::<f64, D, D>::identity() + SMatrix::from_fn(|_, _| 0.2 * r.next());
        let w = r.psd::<D>(0.05);
        Case {
            a,
            b: SMatrix::from_fn(|_, _| r.next()),
            phi: SMatrix::from_fn(|_, _| 0.3 * r.next()),
            q: SMatrix::from_fn(|i, j| if i == j { 1.05 + 0.95 * r.next() } else { 0.0 }),
            y: r.psd::<N>(0.1),
            // Thresholds from 0 (one coordinate untailed) to 2, means around them.
            eta: (0..D).map(|_| (1.0 + r.next()).max(0.0)).collect(),
            x: SVector::from_fn(|_, _| 2.0 * r.next()),
            psi: r.psd::<D>(1.0),
            v: r.psd::<D>(0.2),
            look: Lookahead::new(&a, &w, h),
        }
    }

    fn run<E: ExpKind, const D: usize, const N: usize>(c: &Case<D, N>, sc: &mut VoiScratch) -> f64 {
        let wts = Weights {
            q: &c.q,
            y: &c.y,
            eta: &c.eta,
        };
        value_with::<E, D, N>(&c.look, &c.a, &c.b, &c.phi, &wts, &c.x, &c.psi, &c.v, sc)
    }

    fn direct<const D: usize, const N: usize>(c: &Case<D, N>) -> f64 {
        let wts = Weights {
            q: &c.q,
            y: &c.y,
            eta: &c.eta,
        };
        value_direct(&c.look, &c.a, &c.b, &c.phi, &wts, &c.x, &c.psi, &c.v)
    }

    /// The two-pass value with libm's exp is `value_direct` bit for bit: only the layout changed.
    fn two_pass_is_direct<const D: usize, const N: usize>(seed: u64) {
        let mut r = Lcg(seed);
        let mut sc = VoiScratch::default();
        for i in 0..300 {
            let c = case::<D, N>(&mut r, 1 + i % 25);
            let (got, want) = (run::<Libm, D, N>(&c, &mut sc), direct(&c));
            assert_eq!(got.to_bits(), want.to_bits(), "case {i}: {got} vs {want}");
        }
    }

    #[test]
    fn two_pass_value_with_libm_exp_is_the_direct_value_bit_for_bit() {
        two_pass_is_direct::<1, 1>(1);
        two_pass_is_direct::<2, 1>(2);
        two_pass_is_direct::<3, 2>(3);
        two_pass_is_direct::<4, 1>(4);
    }

    /// The bound on |tail_second_moments - tail_second_moment| that exp_neg's two ulp give: each of
    /// the four exps (two in the erfcs, two in the densities) moves by at most 2^-51 of itself, so
    /// each term of the moment by 2^-51 of its magnitude (an erfc's 2 - r by 2^-51 r), and the
    /// operations after it, the same on both sides, round the moved values once more each: 8 eps of
    /// the magnitude m2 (sf(a) + sf(-b)) + s (phi(a) |mu + eta| + phi(b) |mu - eta|) <= 2 m2 + ....
    fn moment_bound(mu: f64, s2: f64, eta: f64) -> f64 {
        if s2 <= 0.0 || s2.is_nan() {
            return 0.0;
        }
        let s = s2.sqrt();
        let (a, b) = ((eta - mu) / s, (-eta - mu) / s);
        let pdf = |z: f64| INV_SQRT_2PI * (-0.5 * z * z).exp();
        let mag = 2.0 * (mu * mu + s2) + s * (pdf(a) * (mu + eta).abs() + pdf(b) * (mu - eta).abs());
        8.0 * f64::EPSILON * mag
    }

    #[test]
    fn batched_tail_moments_are_the_scalar_ones_within_exp_negs_two_ulp() {
        let mut r = Lcg(11);
        let n = 4099;
        let mut mu = Vec::with_capacity(n);
        let mut s2 = Vec::with_capacity(n);
        let mut eta = Vec::with_capacity(n);
        for i in 0..n {
            // Variances from 1e-8 to 1e4, means to 40 standard deviations, thresholds to 3.
            s2.push(10f64.powf(6.0 * r.next() - 2.0) * if i % 7 == 0 { 1e-6 } else { 1.0 });
            mu.push(40.0 * r.next() * s2[i].sqrt());
            eta.push(1.5 * (1.0 + r.next()));
        }
        // The edges: point masses, a negative and a NaN variance, a zero threshold.
        for (m, v, e) in [
            (0.5, 0.0, 0.4),
            (0.3, 0.0, 0.4),
            (0.3, -1.0, 0.4),
            (0.3, f64::NAN, 0.4),
            (0.3, 2.0, 0.0),
            (0.0, 1e300, 1.0),
        ] {
            mu.push(m);
            s2.push(v);
            eta.push(e);
        }
        let mut out = vec![0.0; mu.len()];
        tail_second_moments(&mu, &s2, &eta, &mut out);
        for i in 0..mu.len() {
            let want = tail_second_moment(mu[i], s2[i], eta[i]);
            let tol = moment_bound(mu[i], s2[i], eta[i]);
            assert!(
                (out[i] - want).abs() <= tol,
                "({}, {}, {}): {} vs {want} (tol {tol})",
                mu[i],
                s2[i],
                eta[i],
                out[i]
            );
        }
        // The point masses exactly.
        let k = n;
        assert_eq!(out[k], 0.25);
        assert_eq!(out[k + 1], 0.0);
        assert_eq!(out[k + 2], 0.0);
        assert_eq!(out[k + 3], 0.0);
    }

    /// Every build of the batch gives the portable build's bits (the same operations in lanes).
    #[test]
    fn every_build_of_the_tail_moments_gives_the_same_bits() {
        use crate::simd::Level;
        let mut r = Lcg(12);
        let n = 1003;
        let mu: Vec<f64> = (0..n).map(|_| 3.0 * r.next()).collect();
        let s2: Vec<f64> = (0..n).map(|i| if i % 50 == 0 { 0.0 } else { 1.5 * (1.0 + r.next()) }).collect();
        let eta: Vec<f64> = (0..n).map(|_| 1.0 + r.next()).collect();
        let mut base = vec![0.0; n];
        tail_second_moments_with(Level::Portable, &mu, &s2, &eta, &mut base);
        for level in [Level::Avx2, Level::Avx512] {
            let mut out = vec![0.0; n];
            tail_second_moments_with(level, &mu, &s2, &eta, &mut out);
            for i in 0..n {
                assert_eq!(out[i].to_bits(), base[i].to_bits(), "{level:?} at {i}");
            }
        }
    }

    /// The shipped value against `value_direct`: the moments move within `moment_bound` each, and
    /// the sums after them, the same operations on both sides, round the moved terms once more per
    /// addition: |difference| <= sum_i q_i bound_i + 2 (H (2 D + 1)) eps (sum of |terms|).
    fn fast_is_direct_within_the_bound<const D: usize, const N: usize>(seed: u64) {
        let mut r = Lcg(seed);
        let mut sc = VoiScratch::default();
        for i in 0..200 {
            let c = case::<D, N>(&mut r, 1 + i % 25);
            if c.eta.iter().all(|&e| e == 0.0) {
                continue;
            }
            let got = run::<Fast, D, N>(&c, &mut sc);
            let want = run::<Libm, D, N>(&c, &mut sc);
            let h = c.look.a_pow.len();
            let (mut moved, mut mag) = (0.0, 0.0);
            for hh in 0..h {
                mag += sc.action[hh].abs();
                for j in 0..2 * D {
                    let k = 2 * hh * D + j;
                    let q = c.q[(j % D, j % D)];
                    moved += q * moment_bound(sc.mu[k], sc.s2[k], sc.eta[k]);
                    mag += q * sc.moment[k].abs();
                }
            }
            let tol = moved + 2.0 * (h * (2 * D + 1)) as f64 * f64::EPSILON * mag;
            assert!((got - want).abs() <= tol, "case {i}: {got} vs {want} (tol {tol})");
        }
    }

    #[test]
    fn shipped_value_is_the_direct_value_within_the_derived_bound() {
        fast_is_direct_within_the_bound::<1, 1>(21);
        fast_is_direct_within_the_bound::<2, 1>(22);
        fast_is_direct_within_the_bound::<3, 2>(23);
    }

    /// The quadratic cost takes `value_direct`'s own pass.
    #[test]
    fn quadratic_value_is_the_direct_one() {
        let mut r = Lcg(5);
        let mut sc = VoiScratch::default();
        for i in 0..50 {
            let mut c = case::<2, 1>(&mut r, 1 + i % 20);
            c.eta = vec![0.0, 0.0];
            assert_eq!(run::<Fast, 2, 1>(&c, &mut sc).to_bits(), direct(&c).to_bits());
        }
    }
}
