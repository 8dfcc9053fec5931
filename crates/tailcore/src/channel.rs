//! Wireless uplink: block-fading draw, SNR (eq. 3), power policies and the MMSE receiver (eq. 4-5).

use crate::error::{check_finite, check_positive, Error, Result};
use nalgebra::{allocator::Allocator, Cholesky, DefaultAllocator, Dim, OMatrix, SMatrix, SVector};

/// dBm to mW: p_mW = 10^(dBm / 10).
#[inline]
pub fn dbm_to_mw(dbm: f64) -> f64 {
    10f64.powf(dbm / 10.0)
}

/// mW to dBm.
#[inline]
pub fn mw_to_dbm(mw: f64) -> f64 {
    10.0 * mw.log10()
}

/// dB to a linear ratio (gamma_0 = 20 dB is 100).
#[inline]
pub fn db_to_linear(db: f64) -> f64 {
    10f64.powf(db / 10.0)
}

named_kinds! {
    /// Fading model of the uplink channel H.
    pub enum ChannelKind ("channel") {
        /// i.i.d. CN(0, 1) entries (Rayleigh); the receiver sees the real composite
        /// F = [Re; Im](Omega H).
        Complex = "complex",
        /// i.i.d. N(0, 1) real entries; F = Omega H.
        Real = "real",
    }
}

impl ChannelKind {
    /// Standard normals one draw of H consumes.
    pub fn normals_per_draw(self, d: usize) -> usize {
        match self {
            ChannelKind::Complex => 2 * d * d,
            ChannelKind::Real => d * d,
        }
    }
    /// Rows of the real-composite channel F.
    pub fn rows(self, d: usize) -> usize {
        match self {
            ChannelKind::Complex => 2 * d,
            ChannelKind::Real => d,
        }
    }
    /// Receiver noise variance per real dimension: N0/2 for the complex channel, N0 for the real one.
    pub fn noise_var(self, n0: f64) -> f64 {
        match self {
            ChannelKind::Complex => 0.5 * n0,
            ChannelKind::Real => n0,
        }
    }
}

/// Builds F (row-major, rows x d) and returns ||H||_F^2 from standard normals `z`.
///
/// Complex: H = (Z_re + i Z_im)/sqrt(2) with Z_re = z[..d*d], Z_im = z[d*d..] (row-major),
/// F = [Omega Re H; Omega Im H]. Real: H = Z, F = Omega H. `omega_obs` is Omega, row-major d x d.
pub fn channel_from_normals(
    kind: ChannelKind,
    d: usize,
    z: &[f64],
    omega_obs: &[f64],
    f_out: &mut [f64],
) -> f64 {
    // The small dimensions as constants, so the loops unroll; the simulator calls this for every
    // system every slot.
    with_const_n!(
        d,
        channel_n,
        channel_body(kind, d, z, omega_obs, f_out),
        kind,
        z,
        omega_obs,
        f_out
    )
}

#[inline(always)]
fn channel_n<const N: usize>(
    kind: ChannelKind,
    z: &[f64],
    omega_obs: &[f64],
    f_out: &mut [f64],
) -> f64 {
    channel_body(kind, N, z, omega_obs, f_out)
}

#[inline(always)]
fn channel_body(
    kind: ChannelKind,
    d: usize,
    z: &[f64],
    omega_obs: &[f64],
    f_out: &mut [f64],
) -> f64 {
    let (parts, scale) = parts_scale(kind);
    for part in 0..parts {
        let h = &z[part * d * d..(part + 1) * d * d];
        for i in 0..d {
            for j in 0..d {
                let mut acc = 0.0;
                for l in 0..d {
                    acc += omega_obs[i * d + l] * h[l * d + j];
                }
                f_out[(part * d + i) * d + j] = acc * scale;
            }
        }
    }
    channel_power(kind, d, z)
}

#[inline(always)]
fn parts_scale(kind: ChannelKind) -> (usize, f64) {
    match kind {
        ChannelKind::Complex => (2, std::f64::consts::FRAC_1_SQRT_2),
        ChannelKind::Real => (1, 1.0),
    }
}

/// ||H||_F^2 of the channel drawn from the standard normals `z` (as `channel_from_normals`
/// returns it, the same sums in the same order), without forming F: the power and eligibility
/// of eq. (3) need only this, and F only a system that transmits (or is priced) needs.
#[inline]
pub fn channel_power(kind: ChannelKind, d: usize, z: &[f64]) -> f64 {
    let (parts, scale) = parts_scale(kind);
    let mut h2 = 0.0;
    for part in 0..parts {
        let h = &z[part * d * d..(part + 1) * d * d];
        h2 += h.iter().map(|v| v * v).sum::<f64>() * scale * scale;
    }
    h2
}

/// Uplink SNR, eq. (3): gamma = p ||H||_F^2 / (N0 omega).
#[inline]
pub fn snr(p_mw: f64, h_fro2: f64, n0: f64, bandwidth: f64) -> f64 {
    p_mw * h_fro2 / (n0 * bandwidth)
}

/// The fading of every (system, sub-channel) over a run: a first-order Gauss-Markov process of
/// each standard normal of the channel draw, h(k+1) = rho h(k) + sqrt(1 - rho^2) w(k) with h
/// starting stationary (h = w at its first slot), scaled by the square root of each system's mean
/// channel power gain (its path loss), so that E|h_ij|^2 is that gain (docs/model.md, "Channel").
/// With rho = 0 and unit gains it leaves the draws untouched: the i.i.d. block fading of eq. (2).
pub struct Fading {
    rho: f64,
    innov: f64,
    /// sqrt(gain) per system.
    amp: Vec<f64>,
    /// The last slot's h per system, `per` values each (its C sub-channels' normals).
    state: Vec<f64>,
    per: usize,
    started: Vec<bool>,
}

impl Fading {
    /// The fading of systems with mean channel power gains `gains`, correlation `rho` in
    /// [0, 1) from slot to slot, and `per` normals per system and slot.
    pub fn new(rho: f64, gains: &[f64], per: usize) -> Self {
        let correlated = rho != 0.0;
        Fading {
            rho,
            innov: (1.0 - rho * rho).sqrt(),
            amp: gains.iter().map(|g| g.sqrt()).collect(),
            state: if correlated {
                vec![0.0; gains.len() * per]
            } else {
                Vec::new()
            },
            per,
            started: vec![false; if correlated { gains.len() } else { 0 }],
        }
    }

    /// System m's channel normals `z` of this slot (drawn i.i.d.) turned into its fading.
    #[inline]
    pub fn apply(&mut self, m: usize, z: &mut [f64]) {
        if self.rho != 0.0 {
            let h = &mut self.state[m * self.per..(m + 1) * self.per];
            if self.started[m] {
                for (h, z) in h.iter_mut().zip(z.iter_mut()) {
                    *h = self.rho * *h + self.innov * *z;
                    *z = *h;
                }
            } else {
                h.copy_from_slice(z);
                self.started[m] = true;
            }
        }
        let a = self.amp[m];
        if a != 1.0 {
            z.iter_mut().for_each(|v| *v *= a);
        }
    }
}

/// Q(a, x) = Gamma(a, x) / Gamma(a), the regularized upper incomplete gamma function, for a
/// shape a = `twice_a` / 2 that is an integer or a half-integer (the chi-square laws of a
/// channel's power): Q(n, x) = e^-x sum_{j<n} x^j / j! and
/// Q(n + 1/2, x) = erfc(sqrt x) + e^-x sum_{j<n} x^(j+1/2) / Gamma(j + 3/2) (Abramowitz and
/// Stegun 6.5.13 and 6.5.18 with 26.4.4), erfc by `fastmath::erfc` (fractional error below 1.2e-7).
/// The terms are formed by the recurrence t_j = t_{j-1} x / (j + a0), in this order, in the
/// reference too.
pub fn upper_gamma_regularized(twice_a: usize, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let (n, half) = (twice_a / 2, twice_a % 2 == 1);
    let (mut term, mut sum, base) = if half {
        // x^(1/2) / Gamma(3/2).
        let t = x.sqrt() / (0.5 * std::f64::consts::PI.sqrt());
        (t, 0.0, crate::fastmath::erfc(x.sqrt()))
    } else {
        (1.0, 0.0, 0.0)
    };
    let a0 = if half { 1.5 } else { 1.0 };
    for j in 0..n {
        if j > 0 {
            term *= x / (j as f64 - 1.0 + a0);
        }
        sum += term;
    }
    (base + (-x).exp() * sum).clamp(0.0, 1.0)
}

/// Transmit power policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PowerPolicy {
    /// Always transmit at `p_mw`.
    Fixed { p_mw: f64 },
    /// Truncated channel inversion: the least power reaching gamma_0, if it is at most P_max.
    Inversion,
}

named_kinds! {
    /// The power policies by name.
    pub enum PowerKind ("power") {
        Fixed = "fixed",
        Inversion = "inversion",
    }
}

impl PowerPolicy {
    /// The policy of `kind`, transmitting at `p_mw` when it is fixed.
    pub fn new(kind: PowerKind, p_mw: f64) -> Self {
        match kind {
            PowerKind::Fixed => PowerPolicy::Fixed { p_mw },
            PowerKind::Inversion => PowerPolicy::Inversion,
        }
    }
}

/// The power a system would transmit with and whether it then reaches gamma_0.
///
/// Under truncated inversion a system whose required power exceeds P_max stays silent
/// (power 0, not reachable).
#[inline]
pub fn transmit_power(
    policy: PowerPolicy,
    h_fro2: f64,
    gamma0: f64,
    n0: f64,
    bandwidth: f64,
    p_max_mw: f64,
) -> (f64, bool) {
    match policy {
        PowerPolicy::Fixed { p_mw } => (p_mw, snr(p_mw, h_fro2, n0, bandwidth) >= gamma0),
        PowerPolicy::Inversion => {
            let p = gamma0 * n0 * bandwidth / h_fro2;
            if p.is_finite() && p <= p_max_mw {
                (p, true)
            } else {
                (0.0, false)
            }
        }
    }
}

/// F^T F of the real-composite channel `f` (row-major, `rows` x D), accumulated row by row.
#[inline]
pub fn gram<const D: usize>(f: &[f64], rows: usize) -> SMatrix<f64, D, D> {
    let mut g = SMatrix::<f64, D, D>::zeros();
    for row in 0..rows {
        for i in 0..D {
            for j in 0..D {
                g[(i, j)] += f[row * D + i] * f[row * D + j];
            }
        }
    }
    g
}

/// The MMSE estimate of eq. (4) in information form, x_tilde = (sqrt(p) / nv) V F^T y, of the
/// reception y = sqrt(p) F x + sqrt(nv) n of the state `x` through `f` (row-major, `rows` x D),
/// `noise` holding the `rows` standard normals n and `v` the covariance of `mmse_cov_info`.
#[inline]
pub fn mmse_estimate<const D: usize>(
    f: &[f64],
    rows: usize,
    v: &SMatrix<f64, D, D>,
    x: &SVector<f64, D>,
    noise: &[f64],
    p: f64,
    nv: f64,
) -> SVector<f64, D> {
    // F^T y with y = sqrt(p) F x + n.
    let mut fty = SVector::<f64, D>::zeros();
    for row in 0..rows {
        let mut yr = noise[row] * nv.sqrt();
        for j in 0..D {
            yr += p.sqrt() * f[row * D + j] * x[j];
        }
        for i in 0..D {
            fty[i] += f[row * D + i] * yr;
        }
    }
    v * fty * (p.sqrt() / nv)
}

/// MMSE error covariance in information form: V = (S^-1 + (p / n0) F^T F)^-1.
///
/// Equal to eq. (5), V = S - G sqrt(p) F S, by the matrix inversion lemma, and costs one D x D
/// inversion instead of an r x r one.
pub fn mmse_cov_info<D: Dim>(
    s_inv: &OMatrix<f64, D, D>,
    ftf: &OMatrix<f64, D, D>,
    p: f64,
    n0: f64,
) -> Result<OMatrix<f64, D, D>>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let info = s_inv + ftf * (p / n0);
    Cholesky::new(info)
        .map(|c| c.inverse())
        .ok_or_else(|| Error::NotPositiveDefinite {
            param: "S^-1 + (p/n0) F^T F".into(),
        })
}

/// (G, V) of the MMSE receiver.
pub type MmseOut<R, D> = (OMatrix<f64, D, R>, OMatrix<f64, D, D>);

/// MMSE receiver, eq. (4)-(5): returns (G, V) with G = sqrt(p) S F^T (p F S F^T + n0 I)^-1 and
/// V = S - G sqrt(p) F S, computed through the information form G = (sqrt(p)/n0) V F^T.
pub fn mmse<R: Dim, D: Dim>(
    f: &OMatrix<f64, R, D>,
    s: &OMatrix<f64, D, D>,
    p: f64,
    n0: f64,
) -> Result<MmseOut<R, D>>
where
    DefaultAllocator: Allocator<R, D> + Allocator<D, R> + Allocator<D, D> + Allocator<D>,
{
    check_finite("F", f.iter())?;
    check_finite("S", s.iter())?;
    check_positive("p", p)?;
    check_positive("n0", n0)?;
    check_symmetric("S", s)?;
    let s_inv = Cholesky::new(s.clone())
        .ok_or_else(|| Error::NotPositiveDefinite { param: "S".into() })?
        .inverse();
    let ft = f.transpose();
    let ftf = &ft * f;
    let v = mmse_cov_info(&s_inv, &ftf, p, n0)?;
    let g = (&v * ft) * (p.sqrt() / n0);
    Ok((g, v))
}

/// Rejects a matrix that is not symmetric to a relative 1e-10.
pub fn check_symmetric<D: Dim>(param: &str, m: &OMatrix<f64, D, D>) -> Result<()>
where
    DefaultAllocator: Allocator<D, D>,
{
    let scale = m.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    let (r, c) = m.shape();
    for i in 0..r {
        for j in 0..c {
            if (m[(i, j)] - m[(j, i)]).abs() > 1e-10 * scale {
                return Err(Error::invalid(
                    param,
                    "a symmetric matrix",
                    format!(
                        "entry ({i},{j}) = {} but ({j},{i}) = {}",
                        m[(i, j)],
                        m[(j, i)]
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The receiver of the authors' scripts (`RR.py`, `Proposed.py`, ...; docs/model.md decision 26):
/// with the effective channel G = G_r + i G_i (`f` = [G_r; G_i] row-major, or G_r alone for the
/// real channel), x_hat = Re(sqrt(p) S G^T (p G S G^T + N0 I)^-1 y), y = sqrt(p) G x + n, where G^T
/// is the plain transpose (the conjugate one belongs there) and the noise n is real with standard
/// deviation N0/2 (`noise` holds D standard normals). The complex D x D solve runs as its real
/// 2D x 2D form by Gaussian elimination with partial pivoting, in the reference's order
/// (`reference.channel.receive_as_published`). None when that system is singular.
// Index loops: the sums run in the reference's order, term by term.
#[allow(clippy::needless_range_loop)]
pub fn receive_as_published<const D: usize>(
    f: &[f64],
    s: &SMatrix<f64, D, D>,
    p: f64,
    n0: f64,
    x: &SVector<f64, D>,
    noise: &[f64],
) -> Option<SVector<f64, D>> {
    let complex = f.len() == 2 * D * D;
    let gr = |i: usize, j: usize| f[i * D + j];
    let gi = |i: usize, j: usize| if complex { f[(D + i) * D + j] } else { 0.0 };
    let sp = p.sqrt();
    // A = G S.
    let mut ar = [[0.0; D]; D];
    let mut ai = [[0.0; D]; D];
    for i in 0..D {
        for j in 0..D {
            let (mut r, mut im) = (gr(i, 0) * s[(0, j)], gi(i, 0) * s[(0, j)]);
            for k in 1..D {
                r += gr(i, k) * s[(k, j)];
                im += gi(i, k) * s[(k, j)];
            }
            ar[i][j] = r;
            ai[i][j] = im;
        }
    }
    // The real form [[C_r, -C_i], [C_i, C_r]] of C = p A G^T + N0 I, and [y_r; y_i].
    let n2 = 2 * D;
    let mut m = [[0.0; 8]; 8];
    let mut z = [0.0; 8];
    for i in 0..D {
        for j in 0..D {
            let dot = |a: &[[f64; D]; D], g: &dyn Fn(usize, usize) -> f64| {
                let mut acc = a[i][0] * g(j, 0);
                for k in 1..D {
                    acc += a[i][k] * g(j, k);
                }
                acc
            };
            let eye = if i == j { n0 } else { 0.0 };
            let cr = p * (dot(&ar, &gr) - dot(&ai, &gi)) + eye;
            let ci = p * (dot(&ar, &gi) + dot(&ai, &gr));
            m[i][j] = cr;
            m[i][D + j] = -ci;
            m[D + i][j] = ci;
            m[D + i][D + j] = cr;
        }
        let (mut yr, mut yi) = (gr(i, 0) * x[0], gi(i, 0) * x[0]);
        for k in 1..D {
            yr += gr(i, k) * x[k];
            yi += gi(i, k) * x[k];
        }
        z[i] = sp * yr + (n0 / 2.0) * noise[i];
        z[D + i] = sp * yi;
    }
    for col in 0..n2 {
        let mut piv = col;
        for r in col + 1..n2 {
            if m[r][col].abs() > m[piv][col].abs() {
                piv = r;
            }
        }
        if piv != col {
            m.swap(col, piv);
            z.swap(col, piv);
        }
        let pv = m[col][col];
        if pv == 0.0 || !pv.is_finite() {
            return None;
        }
        for r in col + 1..n2 {
            let fr = m[r][col] / pv;
            for c in col..n2 {
                m[r][c] -= fr * m[col][c];
            }
            z[r] -= fr * z[col];
        }
    }
    for r in (0..n2).rev() {
        let mut acc = z[r];
        for k in r + 1..n2 {
            acc -= m[r][k] * z[k];
        }
        z[r] = acc / m[r][r];
    }
    // Re(G^T zc) = G_r^T z_r - G_i^T z_i, then sqrt(p) S of it.
    let mut t = [0.0; D];
    for (j, tj) in t.iter_mut().enumerate() {
        let (mut a, mut b) = (gr(0, j) * z[0], gi(0, j) * z[D]);
        for k in 1..D {
            a += gr(k, j) * z[k];
            b += gi(k, j) * z[D + k];
        }
        *tj = a - b;
    }
    let mut out = SVector::<f64, D>::zeros();
    for i in 0..D {
        let mut acc = s[(i, 0)] * t[0];
        for k in 1..D {
            acc += s[(i, k)] * t[k];
        }
        out[i] = sp * acc;
    }
    out.iter().all(|v| v.is_finite()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, Matrix2};

    /// Closed forms: Q(1, x) = e^-x, Q(2, x) = e^-x (1 + x), Q(4, x) = e^-x (1 + x + x^2/2 + x^3/6),
    /// Q(1/2, x) = erfc(sqrt x), Q(3/2, x) = erfc(sqrt x) + 2 sqrt(x / pi) e^-x (the erfc of
    /// Numerical Recipes' fit, fractional error below 1.2e-7).
    #[test]
    fn upper_gamma_closed_forms() {
        for x in [1e-3f64, 0.15, 1.0, 3.7, 20.0] {
            let e = (-x).exp();
            let rel = |a: f64, b: f64| (a - b).abs() / b;
            assert!(rel(upper_gamma_regularized(2, x), e) < 1e-15);
            assert!(rel(upper_gamma_regularized(4, x), e * (1.0 + x)) < 1e-15);
            let q4 = e * (1.0 + x + x * x / 2.0 + x * x * x / 6.0);
            assert!(rel(upper_gamma_regularized(8, x), q4) < 1e-14);
            let erfc = crate::fastmath::erfc(x.sqrt());
            assert!(rel(upper_gamma_regularized(1, x), erfc) < 1e-15);
            let q32 = erfc + 2.0 * (x / std::f64::consts::PI).sqrt() * e;
            assert!(rel(upper_gamma_regularized(3, x), q32) < 1e-14);
        }
        assert_eq!(upper_gamma_regularized(8, 0.0), 1.0);
        assert_eq!(upper_gamma_regularized(8, 1e6), 0.0);
    }

    /// Closed forms of the published receiver with S = I and no noise: through G = I the estimate
    /// is x / (1 + N0); through G = i I (H^T where H^H belongs) it is x / (1 - N0) with p = 1.
    #[test]
    fn receive_as_published_closed_forms() {
        let x = SVector::<f64, 2>::new(0.3, -2.0);
        let s = SMatrix::<f64, 2, 2>::identity();
        let real_i = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        let got = receive_as_published(&real_i, &s, 1.0, 0.5, &x, &[0.0, 0.0]).unwrap();
        assert!((got - x / 1.5).norm() < 1e-15);
        let imag_i = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
        let got = receive_as_published(&imag_i, &s, 1.0, 0.5, &x, &[0.0, 0.0]).unwrap();
        assert!((got - x / (1.0 - 0.5)).norm() < 1e-15);
        // The real noise enters with standard deviation N0/2 on the real parts only.
        let got = receive_as_published(&real_i, &s, 1.0, 0.5, &x, &[1.0, 0.0]).unwrap();
        assert!((got[0] - (0.3 + 0.25) / 1.5).abs() < 1e-15);
        // Nothing received and no noise: a singular system.
        assert!(receive_as_published(&[0.0; 8], &s, 1.0, 0.0, &x, &[0.0, 0.0]).is_none());
    }

    #[test]
    fn dbm_roundtrip() {
        assert!((dbm_to_mw(30.0) - 1000.0).abs() < 1e-9);
        assert!((mw_to_dbm(dbm_to_mw(28.2)) - 28.2).abs() < 1e-12);
        assert!((db_to_linear(20.0) - 100.0).abs() < 1e-12);
    }

    #[test]
    fn info_form_matches_eq_4_5() {
        let f = DMatrix::from_row_slice(4, 2, &[0.3, -1.2, 0.7, 0.1, -0.4, 0.9, 1.1, 0.2]);
        let s = DMatrix::from_row_slice(2, 2, &[1.5, 0.3, 0.3, 0.8]);
        let (p, n0) = (3.0, 0.5);
        let (g, v) = mmse(&f, &s, p, n0).unwrap();
        let inner = (&f * &s * f.transpose()) * p + DMatrix::identity(4, 4) * n0;
        let g_ref = (&s * f.transpose()) * p.sqrt() * inner.try_inverse().unwrap();
        let v_ref = &s - &g_ref * p.sqrt() * &f * &s;
        assert!((g - g_ref).amax() < 1e-12);
        assert!((v - v_ref).amax() < 1e-12);
    }

    #[test]
    fn inversion_power_hits_gamma0_or_is_silent() {
        let (p, ok) = transmit_power(PowerPolicy::Inversion, 0.5, 100.0, 1.0, 1.0, 1000.0);
        assert!(ok && (snr(p, 0.5, 1.0, 1.0) - 100.0).abs() < 1e-9);
        let (p, ok) = transmit_power(PowerPolicy::Inversion, 0.01, 100.0, 1.0, 1.0, 1000.0);
        assert!(!ok && p == 0.0);
        let m = Matrix2::new(1.0, 0.0, 0.0, 1.0);
        assert!(check_symmetric("S", &m).is_ok());
    }
}
