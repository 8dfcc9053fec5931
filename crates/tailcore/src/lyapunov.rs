//! Control-theoretic kernels: DARE and the LQR gain, the discrete Lyapunov equation,
//! the fitted feedback gain (eq. 12), and the scheduling bound Upsilon/Gamma, G_l (eq. 13-15, 21).

use crate::error::{check_finite, Error, Result};
use nalgebra::{
    allocator::Allocator, Cholesky, DefaultAllocator, Dim, DimMin, OMatrix, OVector, SMatrix, LU,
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
/// This is the DISCRETE form of the Lyapunov equation under eq. (9) (docs/design.md, "Control": the paper prints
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
///
/// Never inlined, because rustc 1.95.0 (LLVM 22.1.2) miscompiles the doubling when it is inlined
/// into a caller's loop at opt-level 3: in `examples/o3_dlyap.rs` (`cargo run --release --example
/// o3_dlyap`), the vectorized 2 x 2 product `a = &a * &a` computes the new entry a_21 as
/// `a21 a21 + a22 a21` instead of `a21 a11 + a22 a21` (one SSE lane multiplies by the wrong
/// operand: `xmm1 * xmm1` where `[a11, a11] * xmm1` is meant; read off the machine code with gdb
/// on the first iteration of the failing case). The source is safe code (ours and nalgebra's
/// static-size product, which reads no uninitialised memory: valgrind is clean), so this is a
/// compiler bug (with `-C llvm-args=-vectorize-slp=false` the reproducer is compiled correctly,
/// pointing at LLVM's SLP vectorizer), not undefined behaviour of this crate. It depends on the surrounding code (the
/// same loop with one more `println!` is compiled correctly), so the guard is this attribute and
/// the release-profile test run of CI (`closed_form_2x2_lyapunov_...`), which caught it.
#[inline(never)]
pub fn dlyap_unchecked<D: Dim>(
    ac: &OMatrix<f64, D, D>,
    qz: &OMatrix<f64, D, D>,
) -> Option<OMatrix<f64, D, D>>
where
    DefaultAllocator: Allocator<D, D>,
{
    dlyap_doubling_inlinable(ac, qz)
}

/// The doubling of `dlyap_unchecked` without its `#[inline(never)]` guard, for the compiler-bug
/// reproducer `examples/o3_dlyap.rs` only: use `dlyap_unchecked`.
#[doc(hidden)]
#[inline]
pub fn dlyap_doubling_inlinable<D: Dim>(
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

/// `dlyap_unchecked` for the simulator's fixed-size matrices: for D = 2 the symmetric Z solves a
/// 3 x 3 linear system (the Kronecker form of the reference with the symmetry folded in), solved
/// by Gaussian elimination with partial pivoting, after the Jury test for Schur stability
/// (|det| < 1 and |tr| < 1 + det). That is ~60 flops against the doubling's ~40 per squaring times
/// up to a dozen squarings when the closed loop is slow, and it is solved every slot for every
/// system by the control-aware scheduler. Other D use the doubling.
pub fn dlyap_fixed<const D: usize>(
    ac: &SMatrix<f64, D, D>,
    qz: &SMatrix<f64, D, D>,
) -> Option<SMatrix<f64, D, D>> {
    if D != 2 {
        return dlyap_unchecked(ac, qz);
    }
    let (a, b, c, d) = (ac[(0, 0)], ac[(0, 1)], ac[(1, 0)], ac[(1, 1)]);
    let det = a * d - b * c;
    let tr = a + d;
    if !(det.abs() < 1.0 && tr.abs() < 1.0 + det) {
        return None;
    }
    // Unknowns (z11, z12, z22) of A^T Z A - Z = -Q with Z symmetric.
    let q12 = 0.5 * (qz[(0, 1)] + qz[(1, 0)]);
    let mut m = [
        [a * a - 1.0, 2.0 * a * c, c * c, -qz[(0, 0)]],
        [a * b, a * d + b * c - 1.0, c * d, -q12],
        [b * b, 2.0 * b * d, d * d - 1.0, -qz[(1, 1)]],
    ];
    for col in 0..3 {
        let piv = (col..3)
            .max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))
            .unwrap_or(col);
        m.swap(col, piv);
        let p = m[col][col];
        if p == 0.0 || !p.is_finite() {
            return None;
        }
        let pivot_row = m[col];
        for r in m.iter_mut().skip(col + 1) {
            let f = r[col] / p;
            for (v, pv) in r.iter_mut().zip(pivot_row.iter()).skip(col) {
                *v -= f * pv;
            }
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let mut v = m[row][3];
        for k in row + 1..3 {
            v -= m[row][k] * x[k];
        }
        x[row] = v / m[row][row];
    }
    if !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut z = SMatrix::<f64, D, D>::zeros();
    z[(0, 0)] = x[0];
    z[(0, 1)] = x[1];
    z[(1, 0)] = x[1];
    z[(1, 1)] = x[2];
    Some(z)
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
/// structure-preserving doubling algorithm, refined by Newton (Hewer) when (A, Q) is not detectable.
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
    if Cholesky::new(r.clone()).is_none() {
        return Err(Error::NotPositiveDefinite { param: "R".into() });
    }
    let (d_dim, _) = a.shape_generic();
    let eye = OMatrix::<f64, D, D>::identity_generic(d_dim, d_dim);
    if !is_psd(q) {
        return Err(Error::invalid(
            "Q",
            "a positive semidefinite matrix",
            "a matrix with a negative eigenvalue",
        ));
    }
    if let Some(p) = sda(a, b, q, r) {
        if let Some(k) = lqr_gain_from_p(a, b, &p, r) {
            if is_schur_stable(&(a - b * &k)) {
                return Ok(p);
            }
        }
    }
    // Doubling from H_0 = Q reaches the stabilizing solution when (A, Q) is detectable; otherwise
    // refine by Newton (Hewer) from the stabilizing gain of the detectable problem (A, B, Q + I, R).
    hewer(a, b, q, r, &eye)
}

/// Structure-preserving doubling: H_k -> P with A_0 = A, G_0 = B R^-1 B^T, H_0 = Q;
/// `None` if it breaks down or does not converge.
fn sda<D: DimMin<D, Output = D>, N: DimMin<N, Output = N>>(
    a: &OMatrix<f64, D, D>,
    b: &OMatrix<f64, D, N>,
    q: &OMatrix<f64, D, D>,
    r: &OMatrix<f64, N, N>,
) -> Option<OMatrix<f64, D, D>>
where
    DefaultAllocator: Allocator<D, D>
        + Allocator<D, N>
        + Allocator<N, D>
        + Allocator<N, N>
        + Allocator<D>
        + Allocator<N>,
{
    let (d_dim, _) = a.shape_generic();
    let eye = OMatrix::<f64, D, D>::identity_generic(d_dim, d_dim);
    let mut ak = a.clone();
    let mut gk = b * Cholesky::new(r.clone())?.solve(&b.transpose());
    let mut hk = q.clone();
    for _ in 0..100 {
        let lu = LU::new(&eye + &gk * &hk);
        let wa = lu.solve(&ak)?;
        let wg = lu.solve(&gk)?;
        let a_next = &ak * &wa;
        let g_next = &gk + &ak * wg * ak.transpose();
        let h_next = &hk + ak.transpose() * &hk * &wa;
        if !h_next.iter().all(|v| v.is_finite()) {
            return None;
        }
        let delta = (&h_next - &hk).norm();
        let converged = delta <= 1e-13 * h_next.norm().max(1e-300);
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if converged {
            return Some((&hk + hk.transpose()) * 0.5);
        }
    }
    None
}

/// Newton-Kleinman (Hewer) iteration for the DARE from a stabilizing gain K_0:
/// P_j solves (A - B K_j)^T P (A - B K_j) - P + Q + K_j^T R K_j = 0, K_{j+1} = (R + B^T P B)^-1 B^T P A.
fn hewer<D: DimMin<D, Output = D>, N: DimMin<N, Output = N>>(
    a: &OMatrix<f64, D, D>,
    b: &OMatrix<f64, D, N>,
    q: &OMatrix<f64, D, D>,
    r: &OMatrix<f64, N, N>,
    eye: &OMatrix<f64, D, D>,
) -> Result<OMatrix<f64, D, D>>
where
    DefaultAllocator: Allocator<D, D>
        + Allocator<D, N>
        + Allocator<N, D>
        + Allocator<N, N>
        + Allocator<D>
        + Allocator<N>,
{
    let fail = |reason: &str| Error::NoStabilizingSolution {
        reason: reason.into(),
    };
    let q_reg = q + eye;
    let p0 = sda(a, b, &q_reg, r).ok_or_else(|| fail("(A, B) is not stabilizable"))?;
    let mut k = lqr_gain_from_p(a, b, &p0, r).ok_or_else(|| fail("R + B^T P B is singular"))?;
    let mut p_prev: Option<OMatrix<f64, D, D>> = None;
    for _ in 0..100 {
        let ac = a - b * &k;
        let qk = q + k.transpose() * r * &k;
        let p = dlyap_unchecked(&ac, &qk).ok_or_else(|| fail("(A, B) is not stabilizable"))?;
        let p = (&p + p.transpose()) * 0.5;
        k = lqr_gain_from_p(a, b, &p, r).ok_or_else(|| fail("R + B^T P B is singular"))?;
        if let Some(pp) = &p_prev {
            if (&p - pp).norm() <= 1e-13 * p.norm().max(1e-300) {
                return if is_schur_stable(&(a - b * &k)) {
                    Ok(p)
                } else {
                    Err(fail("the Newton iteration lost stability"))
                };
            }
        }
        p_prev = Some(p);
    }
    Err(fail("the Newton iteration did not converge"))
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

/// Smallest accepted Cholesky pivot (squared) of the column-equilibrated X^T X: below it the
/// window's states are collinear to round-off and Phi is not determined.
pub const GAIN_PIVOT_TOL: f64 = 1e-10;

/// Least-squares feedback gain, eq. (12): Phi minimizing sum_k ||u_k + Phi x_k||^2 from the
/// normal equations (X^T X) Phi^T = -X^T U, solved on the column-equilibrated matrix
/// C = S X^T X S (S = diag(1/sqrt(diag X^T X))) so that the singularity test does not depend on
/// the units of the state. `None` if a pivot of C's Cholesky factor is below `GAIN_PIVOT_TOL`.
pub fn fit_gain_normal<D: Dim, N: Dim>(
    xtx: &OMatrix<f64, D, D>,
    xtu: &OMatrix<f64, D, N>,
) -> Option<OMatrix<f64, N, D>>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D, N> + Allocator<N, D> + Allocator<D>,
{
    let (d_dim, _) = xtx.shape_generic();
    let scale = OVector::<f64, D>::from_fn_generic(d_dim, nalgebra::Const::<1>, |i, _| {
        let v = xtx[(i, i)];
        if v > 0.0 && v.is_finite() {
            1.0 / v.sqrt()
        } else {
            0.0
        }
    });
    if scale.iter().any(|&v| v == 0.0) {
        return None;
    }
    let c = OMatrix::<f64, D, D>::from_fn_generic(d_dim, d_dim, |i, j| {
        xtx[(i, j)] * scale[i] * scale[j]
    });
    let chol = Cholesky::new(c)?;
    if chol
        .l_dirty()
        .diagonal()
        .iter()
        .any(|&l| l * l < GAIN_PIVOT_TOL)
    {
        return None;
    }
    let rhs = OMatrix::<f64, D, N>::from_fn_generic(d_dim, xtu.shape_generic().1, |i, j| {
        xtu[(i, j)] * scale[i]
    });
    let sol = chol.solve(&rhs);
    let phi_t = OMatrix::<f64, D, N>::from_fn_generic(d_dim, xtu.shape_generic().1, |i, j| {
        sol[(i, j)] * scale[i]
    });
    if phi_t.iter().all(|v| v.is_finite()) {
        Some(-phi_t.transpose())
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

/// Upsilon and Gamma of eq. (13), with (B Phi) in Gamma's second trace (docs/design.md, "Scheduling bound"):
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
/// 1 when Gamma > 0, else 0 (docs/design.md, "Scheduling bound").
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

    #[test]
    fn closed_form_2x2_lyapunov_solves_the_equation_and_matches_the_doubling() {
        let mut rng = crate::rng::Rng::for_run(21, 0);
        let mut compared = 0;
        for _ in 0..2000 {
            let ac = Matrix2::from_fn(|_, _| 0.8 * rng.normal());
            let g = Matrix2::from_fn(|_, _| rng.normal());
            let q = g * g.transpose() + Matrix2::identity() * 0.1;
            let fast = dlyap_fixed(&ac, &q);
            let rho = ac
                .complex_eigenvalues()
                .iter()
                .map(|v| v.norm())
                .fold(0.0, f64::max);
            assert_eq!(fast.is_some(), rho < 1.0, "{ac} rho {rho}");
            let Some(f) = fast else { continue };
            // Backward error: the residual is round-off relative to the terms of the equation.
            let terms = (ac.transpose() * f * ac).norm() + f.norm() + q.norm();
            let resid = ac.transpose() * f * ac - f + q;
            assert!(resid.norm() <= 1e-13 * terms, "{resid} for {ac}");
            // Forward agreement with the doubling where both are well conditioned (||Ac|| < 0.95:
            // no transient growth, so the doubling's own round-off stays small).
            if ac.norm() < 0.95 {
                let s = dlyap_unchecked(&ac, &q).expect("stable");
                assert!((f - s).norm() <= 1e-12 * s.norm(), "{f} vs {s}");
                compared += 1;
            }
        }
        assert!(compared > 100, "{compared}");
    }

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
    fn dare_without_detectable_q_finds_the_stabilizing_solution() {
        // Q = 0 does not see the unstable mode: doubling from H_0 = Q stays at the (non-stabilizing)
        // solution 0; the stabilizing one is P = 3 (P = 4P - 4P^2/(1+P)).
        let p = dare(
            &Matrix1::new(2.0),
            &Matrix1::new(1.0),
            &Matrix1::new(0.0),
            &Matrix1::new(1.0),
        )
        .unwrap();
        assert!((p[(0, 0)] - 3.0).abs() < 1e-9, "{p}");
    }

    #[test]
    fn fit_gain_rejects_collinear_states_at_any_scale() {
        let t = DMatrix::from_row_slice(3, 1, &[1.0, 0.7, 0.3]);
        for c in [0.1, 1.0 / 3.0, 1e6] {
            let x = DMatrix::from_fn(3, 2, |i, j| t[(i, 0)] * if j == 0 { 1.0 } else { c });
            let u = DMatrix::from_fn(3, 1, |i, _| -t[(i, 0)]);
            assert!(
                matches!(fit_gain(&x, &u), Err(Error::Singular { .. })),
                "c = {c}"
            );
        }
        // Badly scaled but independent columns are fine.
        let x = DMatrix::from_row_slice(3, 2, &[1e-3, 1e9, 2e-3, -1e9, 0.5e-3, 3e9]);
        let k = DMatrix::from_row_slice(1, 2, &[400.0, 2e-9]);
        let u = -(&x * k.transpose());
        assert!((fit_gain(&x, &u).unwrap() - k).amax() < 1e-6);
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
