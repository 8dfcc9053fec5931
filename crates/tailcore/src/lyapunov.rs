//! Control-theoretic kernels: DARE and the LQR gain, the discrete Lyapunov equation,
//! the fitted feedback gain (eq. 12), and the scheduling bound Upsilon/Gamma, G_l (eq. 13-15, 21).

use crate::error::{check_finite, Error, Result};
use nalgebra::{
    allocator::Allocator, Cholesky, DefaultAllocator, Dim, DimMin, OMatrix, OVector, LU,
};

const MAX_DOUBLINGS: usize = 64;

fn square_check<D: Dim>(param: &str, m: &OMatrix<f64, D, D>) -> Result<()>
where
    DefaultAllocator: Allocator<D, D>,
{
    let (r, c) = m.shape();
    if r != c || r == 0 {
        return Err(Error::invalid(
            param,
            "a non-empty square matrix",
            format!("shape ({r}, {c})"),
        ));
    }
    check_finite(param, m.iter())
}

/// Solves the discrete Lyapunov equation Ac^T Z Ac - Z + Qz = 0 by the doubling (Smith) iteration
/// Z <- Z + Ak^T Z Ak, Ak <- Ak^2, which converges iff Ac is Schur stable.
///
/// This is the DISCRETE form of the Lyapunov equation under eq. (9) (DESIGN.md: the paper prints
/// the continuous one). Fails with `NotSchurStable` when Ac's spectral radius is >= 1.
pub fn dlyap<D: Dim>(ac: &OMatrix<f64, D, D>, qz: &OMatrix<f64, D, D>) -> Result<OMatrix<f64, D, D>>
where
    DefaultAllocator: Allocator<D, D>,
{
    square_check("Ac", ac)?;
    square_check("Qz", qz)?;
    if ac.shape() != qz.shape() {
        return Err(Error::invalid(
            "Qz",
            format!("shape {:?} like Ac", ac.shape()),
            format!("{:?}", qz.shape()),
        ));
    }
    dlyap_unchecked(ac, qz).ok_or_else(|| Error::NotSchurStable { param: "Ac".into() })
}

/// `dlyap` without input validation, for the simulator's inner loop; `None` if Ac is not Schur stable.
pub fn dlyap_unchecked<D: Dim>(
    ac: &OMatrix<f64, D, D>,
    qz: &OMatrix<f64, D, D>,
) -> Option<OMatrix<f64, D, D>>
where
    DefaultAllocator: Allocator<D, D>,
{
    let mut a = ac.clone();
    let mut z = qz.clone();
    for _ in 0..MAX_DOUBLINGS {
        let na = a.norm();
        // Remaining terms are bounded by ||A_k||^2 ||Z|| (1 + ||A_k||^4 + ...): below round-off.
        if na < 1e-9 {
            return Some(z);
        }
        if !na.is_finite() || na > 1e150 {
            return None;
        }
        let next = &z + a.transpose() * &z * &a;
        z = next;
        a = &a * &a;
    }
    None
}

/// Spectral radius below one, tested by repeated squaring (no eigen-decomposition needed).
pub fn is_schur_stable<D: Dim>(a: &OMatrix<f64, D, D>) -> bool
where
    DefaultAllocator: Allocator<D, D>,
{
    let mut m = a.clone();
    for _ in 0..MAX_DOUBLINGS {
        let n = m.norm();
        if n < 1e-9 {
            return true;
        }
        if !n.is_finite() || n > 1e150 {
            return false;
        }
        m = &m * &m;
    }
    false
}

/// Positive semidefinite up to round-off: Cholesky of M + 1e-12 max|M| I succeeds.
pub fn is_psd<D: Dim>(m: &OMatrix<f64, D, D>) -> bool
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let (d_dim, _) = m.shape_generic();
    let shift = 1e-12 * m.amax().max(1e-300);
    Cholesky::new(m + OMatrix::<f64, D, D>::identity_generic(d_dim, d_dim) * shift).is_some()
}

/// Stabilizing solution P of the DARE P = A^T P A - A^T P B (R + B^T P B)^-1 B^T P A + Q by the
/// structure-preserving doubling algorithm.
pub fn dare<D: DimMin<D, Output = D>, N: DimMin<N, Output = N>>(
    a: &OMatrix<f64, D, D>,
    b: &OMatrix<f64, D, N>,
    q: &OMatrix<f64, D, D>,
    r: &OMatrix<f64, N, N>,
) -> Result<OMatrix<f64, D, D>>
where
    DefaultAllocator: Allocator<D, D>
        + Allocator<D, N>
        + Allocator<N, D>
        + Allocator<N, N>
        + Allocator<D>
        + Allocator<N>,
{
    square_check("A", a)?;
    square_check("Q", q)?;
    square_check("R", r)?;
    check_finite("B", b.iter())?;
    let dd = a.nrows();
    if b.nrows() != dd {
        return Err(Error::invalid(
            "B",
            format!("{dd} rows like A"),
            format!("{} rows", b.nrows()),
        ));
    }
    if q.nrows() != dd {
        return Err(Error::invalid(
            "Q",
            format!("shape ({dd}, {dd}) like A"),
            format!("{:?}", q.shape()),
        ));
    }
    if r.nrows() != b.ncols() {
        return Err(Error::invalid(
            "R",
            format!("shape ({n}, {n}) for B with {n} columns", n = b.ncols()),
            format!("{:?}", r.shape()),
        ));
    }
    crate::channel::check_symmetric("Q", q)?;
    crate::channel::check_symmetric("R", r)?;
    let r_chol =
        Cholesky::new(r.clone()).ok_or_else(|| Error::NotPositiveDefinite { param: "R".into() })?;
    let (d_dim, _) = a.shape_generic();
    let eye = OMatrix::<f64, D, D>::identity_generic(d_dim, d_dim);
    if !is_psd(q) {
        return Err(Error::invalid(
            "Q",
            "a positive semidefinite matrix",
            "a matrix with a negative eigenvalue",
        ));
    }
    let mut ak = a.clone();
    let mut gk = b * r_chol.solve(&b.transpose());
    let mut hk = q.clone();
    let fail = |reason: &str| Error::NoStabilizingSolution {
        reason: reason.into(),
    };
    for _ in 0..100 {
        let w = &eye + &gk * &hk;
        let lu = LU::new(w);
        let wa = lu
            .solve(&ak)
            .ok_or_else(|| fail("I + G_k H_k became singular"))?;
        let wg = lu
            .solve(&gk)
            .ok_or_else(|| fail("I + G_k H_k became singular"))?;
        let a_next = &ak * &wa;
        let g_next = &gk + &ak * wg * ak.transpose();
        let h_next = &hk + ak.transpose() * &hk * &wa;
        if !h_next.iter().all(|v| v.is_finite()) {
            return Err(fail("the doubling iteration diverged"));
        }
        let delta = (&h_next - &hk).norm();
        let scale = h_next.norm().max(1e-300);
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if delta <= 1e-13 * scale {
            let p = (&hk + hk.transpose()) * 0.5;
            let k = lqr_gain_from_p(a, b, &p, r).ok_or_else(|| fail("R + B^T P B is singular"))?;
            if !is_schur_stable(&(a - b * k)) {
                return Err(fail(
                    "the closed loop A - B K is not Schur stable ((A, B) not stabilizable?)",
                ));
            }
            return Ok(p);
        }
    }
    Err(fail("the doubling iteration did not converge ((A, B) not stabilizable or (A, Q) not detectable?)"))
}

fn lqr_gain_from_p<D: DimMin<D, Output = D>, N: DimMin<N, Output = N>>(
    a: &OMatrix<f64, D, D>,
    b: &OMatrix<f64, D, N>,
    p: &OMatrix<f64, D, D>,
    r: &OMatrix<f64, N, N>,
) -> Option<OMatrix<f64, N, D>>
where
    DefaultAllocator:
        Allocator<D, D> + Allocator<D, N> + Allocator<N, D> + Allocator<N, N> + Allocator<N>,
{
    let bt = b.transpose();
    let s = r + &bt * p * b;
    LU::new(s).solve(&(bt * p * a))
}

/// LQR gain K = (R + B^T P B)^-1 B^T P A with P from `dare`; the control law is u = -K x.
pub fn lqr_gain<D: DimMin<D, Output = D>, N: DimMin<N, Output = N>>(
    a: &OMatrix<f64, D, D>,
    b: &OMatrix<f64, D, N>,
    q: &OMatrix<f64, D, D>,
    r: &OMatrix<f64, N, N>,
) -> Result<OMatrix<f64, N, D>>
where
    DefaultAllocator: Allocator<D, D>
        + Allocator<D, N>
        + Allocator<N, D>
        + Allocator<N, N>
        + Allocator<D>
        + Allocator<N>,
{
    let p = dare(a, b, q, r)?;
    lqr_gain_from_p(a, b, &p, r).ok_or_else(|| Error::Singular {
        param: "R + B^T P B".into(),
    })
}

/// Least-squares feedback gain, eq. (12): Phi minimizing sum_k ||u_k + Phi x_k||^2 from the
/// normal equations (X^T X) Phi^T = -X^T U. `None` if X^T X is singular.
pub fn fit_gain_normal<D: Dim, N: Dim>(
    xtx: &OMatrix<f64, D, D>,
    xtu: &OMatrix<f64, D, N>,
) -> Option<OMatrix<f64, N, D>>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D, N> + Allocator<N, D> + Allocator<D>,
{
    let chol = Cholesky::new(xtx.clone())?;
    let sol = chol.solve(xtu);
    if sol.iter().all(|v| v.is_finite()) {
        Some(-sol.transpose())
    } else {
        None
    }
}

/// Eq. (12) on data: rows of `x` are states, rows of `u` the actions taken, U ~ -X Phi^T.
pub fn fit_gain<S: Dim, D: Dim, N: Dim>(
    x: &OMatrix<f64, S, D>,
    u: &OMatrix<f64, S, N>,
) -> Result<OMatrix<f64, N, D>>
where
    DefaultAllocator: Allocator<S, D>
        + Allocator<S, N>
        + Allocator<D, S>
        + Allocator<D, D>
        + Allocator<D, N>
        + Allocator<N, D>
        + Allocator<D>,
{
    check_finite("X", x.iter())?;
    check_finite("U", u.iter())?;
    if x.nrows() != u.nrows() {
        return Err(Error::invalid(
            "U",
            format!("{} rows like X", x.nrows()),
            format!("{} rows", u.nrows()),
        ));
    }
    if x.nrows() < x.ncols() {
        return Err(Error::invalid(
            "X",
            format!("at least {} rows (one per state dimension)", x.ncols()),
            format!("{} rows", x.nrows()),
        ));
    }
    let xt = x.transpose();
    fit_gain_normal(&(&xt * x), &(&xt * u)).ok_or_else(|| Error::Singular {
        param: "X^T X".into(),
    })
}

/// Upsilon and Gamma of eq. (13), with (B Phi) in Gamma's second trace (DESIGN.md):
/// Upsilon = Tr[(B Phi)^T Z (B Phi) Psi] - Tr[(B Phi)^T Z (B Phi) V],
/// Gamma = x^T (Ac - zeta I)^T Z (Ac - zeta I) x + Tr[(B Phi)^T Z (B Phi) Psi]
///         + Tr[(A^T Z A - zeta Z) Psi] + Tr[Z W],  Ac = A - B Phi.
#[allow(clippy::too_many_arguments)]
pub fn upsilon_gamma<D: Dim, N: Dim>(
    a: &OMatrix<f64, D, D>,
    b: &OMatrix<f64, D, N>,
    phi: &OMatrix<f64, N, D>,
    z: &OMatrix<f64, D, D>,
    x_hat: &OVector<f64, D>,
    psi: &OMatrix<f64, D, D>,
    v: &OMatrix<f64, D, D>,
    w: &OMatrix<f64, D, D>,
    zeta: f64,
) -> (f64, f64)
where
    DefaultAllocator: Allocator<D, D> + Allocator<D, N> + Allocator<N, D> + Allocator<D>,
{
    let bphi = b * phi;
    let m = bphi.transpose() * z * &bphi;
    let tr_m_psi = (&m * psi).trace();
    let upsilon = tr_m_psi - (&m * v).trace();
    let (d_dim, _) = a.shape_generic();
    let e = a - &bphi - OMatrix::<f64, D, D>::identity_generic(d_dim, d_dim) * zeta;
    let ex = &e * x_hat;
    let quad = ex.dot(&(z * &ex));
    let gamma =
        quad + tr_m_psi + ((a.transpose() * z * a - z * zeta) * psi).trace() + (z * w).trace();
    (upsilon, gamma)
}

/// G_l(c) = min(max(c, 0), 1) with c = Gamma / Upsilon (eq. 15); if Upsilon <= 0 the bound is
/// 1 when Gamma > 0, else 0 (DESIGN.md).
#[inline]
pub fn g_l(upsilon: f64, gamma: f64) -> f64 {
    if upsilon <= 0.0 {
        if gamma > 0.0 {
            1.0
        } else {
            0.0
        }
    } else {
        (gamma / upsilon).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, Matrix1, Matrix2, Vector2};

    fn mountain_car() -> (Matrix2<f64>, nalgebra::Matrix2x1<f64>) {
        let (alpha, b) = (0.0025, 3.0);
        (
            Matrix2::new(1.0 + alpha * b, 1.0, alpha * b, 1.0),
            nalgebra::Matrix2x1::new(1.0, 1.0),
        )
    }

    #[test]
    fn dare_residual_is_small() {
        let (a, b) = mountain_car();
        let q = Matrix2::identity();
        let r = Matrix1::new(1.0);
        let p = dare(&a, &b, &q, &r).unwrap();
        let bt = b.transpose();
        let res = a.transpose() * p * a
            - a.transpose() * p * b * (r + bt * p * b).try_inverse().unwrap() * bt * p * a
            + q
            - p;
        assert!(res.amax() < 1e-9 * p.amax());
        let k = lqr_gain(&a, &b, &q, &r).unwrap();
        assert!(is_schur_stable(&(a - b * k)));
    }

    #[test]
    fn dare_rejects_unstabilizable() {
        let a = Matrix2::new(2.0, 0.0, 0.0, 0.5);
        let b = nalgebra::Matrix2x1::new(0.0, 1.0);
        let err = dare(&a, &b, &Matrix2::identity(), &Matrix1::new(1.0)).unwrap_err();
        assert!(matches!(err, Error::NoStabilizingSolution { .. }));
    }

    #[test]
    fn dlyap_residual_and_instability() {
        let ac = Matrix2::new(0.5, 0.4, -0.3, 0.8);
        let z = dlyap(&ac, &Matrix2::identity()).unwrap();
        let res = ac.transpose() * z * ac - z + Matrix2::identity();
        assert!(res.amax() < 1e-12 * z.amax());
        let unstable = Matrix2::new(1.01, 0.0, 0.0, 0.2);
        assert!(matches!(
            dlyap(&unstable, &Matrix2::identity()),
            Err(Error::NotSchurStable { .. })
        ));
        assert!(dlyap(&Matrix2::identity(), &Matrix2::identity()).is_err());
    }

    #[test]
    fn fit_gain_recovers_linear_policy() {
        let k = DMatrix::from_row_slice(1, 2, &[0.7, -0.2]);
        let x = DMatrix::from_fn(20, 2, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        let u = -(&x * k.transpose());
        let phi = fit_gain(&x, &u).unwrap();
        assert!((phi - k).amax() < 1e-12);
    }

    #[test]
    fn upsilon_gamma_finite_difference_in_x() {
        // dGamma/dx = 2 E^T Z E x: check against central differences.
        let (a, b) = mountain_car();
        let phi = nalgebra::Matrix1x2::new(0.4, 0.9);
        let z = Matrix2::new(2.0, 0.3, 0.3, 1.0);
        let psi = Matrix2::new(0.2, 0.0, 0.0, 0.1);
        let v = Matrix2::new(0.01, 0.0, 0.0, 0.02);
        let w = Matrix2::identity() * 0.02;
        let x = Vector2::new(0.3, -0.7);
        let e = a - b * phi - Matrix2::identity() * 0.1;
        let grad = 2.0 * e.transpose() * z * e * x;
        let h = 1e-6;
        for i in 0..2 {
            let mut xp = x;
            let mut xm = x;
            xp[i] += h;
            xm[i] -= h;
            let gp = upsilon_gamma(&a, &b, &phi, &z, &xp, &psi, &v, &w, 0.1).1;
            let gm = upsilon_gamma(&a, &b, &phi, &z, &xm, &psi, &v, &w, 0.1).1;
            assert!(((gp - gm) / (2.0 * h) - grad[i]).abs() < 1e-6);
        }
    }

    #[test]
    fn g_l_cases() {
        assert_eq!(g_l(2.0, 1.0), 0.5);
        assert_eq!(g_l(2.0, 5.0), 1.0);
        assert_eq!(g_l(2.0, -1.0), 0.0);
        assert_eq!(g_l(0.0, 1.0), 1.0);
        assert_eq!(g_l(-1.0, -1.0), 0.0);
    }
}
