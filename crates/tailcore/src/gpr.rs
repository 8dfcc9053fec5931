//! Gaussian-process prediction of missing states: periodic kernel (eq. 16) or the squared-exponential
//! (RBF) kernel of the authors' scripts, posterior mean and variance (eq. 17-18, 23-24), the log
//! marginal likelihood used to choose hyperparameters, and its bounded maximization (the per-slot
//! refit of the authors' scripts, scikit-learn's `GaussianProcessRegressor` with restarts).

use crate::error::{check_finite, check_nonnegative, check_positive, Error, Result};
use nalgebra::{allocator::Allocator, DefaultAllocator, Dim, OMatrix, OVector};

/// Hyperparameters (h, l, s) of the periodic kernel and the observation-noise variance sigma_kappa^2.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GprHyper {
    pub h: f64,
    pub l: f64,
    pub s: f64,
    pub noise: f64,
}

impl GprHyper {
    pub fn validate(&self) -> Result<()> {
        check_positive("h", self.h)?;
        check_positive("l", self.l)?;
        check_positive("s", self.s)?;
        check_nonnegative("noise", self.noise)
    }
}

named_kinds! {
    /// Covariance function of the GP over slot indices.
    pub enum Kernel ("gpr_kernel") {
        /// h^2 exp(-2/l^2 sin^2(pi (k - k')/s)), eq. (16).
        Periodic = "periodic",
        /// h^2 exp(-(k - k')^2 / (2 l^2)): scikit-learn's `ConstantKernel(h^2) * RBF(l)`; `s`
        /// unused.
        Rbf = "rbf",
    }
}

impl Kernel {
    /// k(t1, t2) under `hyper` (without the noise term).
    #[inline]
    pub fn eval(self, t1: f64, t2: f64, hyper: &GprHyper) -> f64 {
        match self {
            Kernel::Periodic => periodic_kernel(t1, t2, hyper.h, hyper.l, hyper.s),
            Kernel::Rbf => {
                let tau = t1 - t2;
                hyper.h * hyper.h * (-0.5 * tau * tau / (hyper.l * hyper.l)).exp()
            }
        }
    }
}

/// Periodic kernel, eq. (16): R(k, k') = h^2 exp(-2/l^2 sin^2(pi (k - k') / s)).
#[inline]
pub fn periodic_kernel(t1: f64, t2: f64, h: f64, l: f64, s: f64) -> f64 {
    let u = std::f64::consts::PI * (t1 - t2) / s;
    let sn = u.sin();
    h * h * (-2.0 * sn * sn / (l * l)).exp()
}

/// A GP posterior over `n` observation times, factored once and shared by all D state dimensions
/// (the kernel matrix depends on times only).
///
/// With a fixed-size `Nn` larger than `n` the matrix is padded with an identity block and zero
/// targets, which leaves mean and variance unchanged and keeps the solve allocation-free.
#[derive(Debug, Clone)]
pub struct GprFactor<Nn: Dim, Dd: Dim>
where
    DefaultAllocator: Allocator<Nn, Nn> + Allocator<Nn, Dd> + Allocator<Nn>,
{
    /// Cholesky factor of K + noise I on the first n rows/columns (identity beyond), stored as
    /// U = L^T (upper triangular).
    chol: OMatrix<f64, Nn, Nn>,
    alpha: OMatrix<f64, Nn, Dd>,
    /// sin and cos of pi t_i / s for each observation time (periodic kernel); fixed-size for a
    /// fixed `Nn`, so a factor of a short window allocates nothing.
    sin_t: OVector<f64, Nn>,
    cos_t: OVector<f64, Nn>,
    /// Observation times (RBF kernel).
    t: Vec<f64>,
    n: usize,
    hyper: GprHyper,
    kernel: Kernel,
}

impl<Nn: Dim, Dd: Dim> GprFactor<Nn, Dd>
where
    DefaultAllocator: Allocator<Nn, Nn> + Allocator<Nn, Dd> + Allocator<Nn> + Allocator<Dd>,
{
    /// Factors K(t, t) + noise I. `y(i, d)` is observation i of dimension d; `nn` must hold at
    /// least `t.len()` rows.
    pub fn new(
        nn: Nn,
        dd: Dd,
        t: &[f64],
        y: impl Fn(usize, usize) -> f64,
        hyper: GprHyper,
    ) -> Result<Self> {
        Self::with_kernel(nn, dd, t, y, hyper, Kernel::Periodic)
    }

    /// As [`GprFactor::new`] with the covariance function `kernel`.
    pub fn with_kernel(
        nn: Nn,
        dd: Dd,
        t: &[f64],
        y: impl Fn(usize, usize) -> f64,
        hyper: GprHyper,
        kernel: Kernel,
    ) -> Result<Self> {
        let n = t.len();
        debug_assert!(nn.value() >= n);
        // sin(pi (t_i - t_j)/s) = sin_i cos_j - cos_i sin_j: n sin_cos calls instead of n^2 sin calls,
        // and the symmetric matrix needs only its lower triangle.
        let mut sin_t = OVector::<f64, Nn>::zeros_generic(nn, nalgebra::Const::<1>);
        let mut cos_t = OVector::<f64, Nn>::zeros_generic(nn, nalgebra::Const::<1>);
        let h2 = hyper.h * hyper.h;
        let inv_l2 = 2.0 / (hyper.l * hyper.l);
        let mut kmat = OMatrix::<f64, Nn, Nn>::identity_generic(nn, nn);
        // Equispaced times (every lag t_i - t_j is exactly t_{i-j} - t_0, as for integer slot
        // times spaced evenly, e.g. round robin's receptions): the matrix is Toeplitz, so n kernel
        // evaluations instead of n(n+1)/2.
        let toeplitz = kernel == Kernel::Periodic
            && n <= FIXED_WINDOW
            && (1..n).all(|i| (0..i).all(|j| t[i] - t[j] == t[i - j] - t[0]));
        if kernel == Kernel::Periodic {
            if toeplitz && n > 2 {
                // The angles advance by a fixed step: rotate (sin, cos) by it instead of calling
                // sin_cos per time (a relative error of about i ulp at the i-th time).
                (sin_t[0], cos_t[0]) = (std::f64::consts::PI * t[0] / hyper.s).sin_cos();
                let (sd, cd) = (std::f64::consts::PI * (t[1] - t[0]) / hyper.s).sin_cos();
                for i in 1..n {
                    let (sp, cp) = (sin_t[i - 1], cos_t[i - 1]);
                    sin_t[i] = sp * cd + cp * sd;
                    cos_t[i] = cp * cd - sp * sd;
                }
            } else {
                for (i, &ti) in t.iter().enumerate() {
                    (sin_t[i], cos_t[i]) = (std::f64::consts::PI * ti / hyper.s).sin_cos();
                }
            }
        }
        let mut lags = [0.0; FIXED_WINDOW];
        if toeplitz {
            for (q, v) in lags.iter_mut().enumerate().take(n) {
                // sin(pi (t_q - t_0) / s) from the sines and cosines already at hand.
                let sn = sin_t[q] * cos_t[0] - cos_t[q] * sin_t[0];
                *v = h2 * (-inv_l2 * sn * sn).exp();
            }
        }
        for i in 0..n {
            for j in 0..=i {
                let kv = match kernel {
                    Kernel::Periodic if toeplitz => lags[i - j],
                    Kernel::Periodic => {
                        let sn = sin_t[i] * cos_t[j] - cos_t[i] * sin_t[j];
                        h2 * (-inv_l2 * sn * sn).exp()
                    }
                    Kernel::Rbf => kernel.eval(t[i], t[j], &hyper),
                };
                let v = kv + if i == j { hyper.noise } else { 0.0 };
                kmat[(i, j)] = v;
                kmat[(j, i)] = v;
            }
        }
        if !cholesky_lower(&mut kmat, n) {
            return Err(Error::NotPositiveDefinite {
                param: "K(t_obs, t_obs) + noise I".into(),
            });
        }
        let mut alpha = OMatrix::<f64, Nn, Dd>::zeros_generic(nn, dd);
        let mut col_stack = [0.0; FIXED_WINDOW];
        let mut col_heap = Vec::new();
        let col: &mut [f64] = if n <= FIXED_WINDOW {
            &mut col_stack[..n]
        } else {
            col_heap.resize(n, 0.0);
            &mut col_heap
        };
        for d in 0..alpha.ncols() {
            for (i, c) in col.iter_mut().enumerate() {
                *c = y(i, d);
            }
            forward_sub(&kmat, col);
            backward_sub(&kmat, col);
            for (i, c) in col.iter().enumerate() {
                alpha[(i, d)] = *c;
            }
        }
        let chol = kmat;
        Ok(GprFactor {
            chol,
            alpha,
            sin_t,
            cos_t,
            t: if kernel == Kernel::Rbf {
                t.to_vec()
            } else {
                Vec::new()
            },
            n,
            hyper,
            kernel,
        })
    }

    /// Posterior mean (one entry per dimension, written to `mean`) and the latent variance
    /// R(k,k) - r^T K^-1 r at time `tq`, eq. (17)-(18).
    pub fn predict_into(&self, tq: f64, mean: &mut [f64]) -> f64 {
        let (nn, _) = self.chol.shape_generic();
        let hp = &self.hyper;
        let n = self.n;
        let (sq, cq) = (std::f64::consts::PI * tq / hp.s).sin_cos();
        let h2 = hp.h * hp.h;
        let inv_l2 = 2.0 / (hp.l * hp.l);
        let r = OVector::<f64, Nn>::from_fn_generic(nn, nalgebra::Const::<1>, |i, _| {
            if i >= n {
                0.0
            } else if self.kernel == Kernel::Periodic {
                let sn = sq * self.cos_t[i] - cq * self.sin_t[i];
                h2 * (-inv_l2 * sn * sn).exp()
            } else {
                self.kernel.eval(tq, self.t[i], hp)
            }
        });
        for (d, m) in mean.iter_mut().enumerate() {
            *m = r.dot(&self.alpha.column(d));
        }
        let mut v = r;
        let v = &mut v.as_mut_slice()[..n];
        forward_sub(&self.chol, v);
        // Clamped at zero: round-off can make it slightly negative when tq is an observation time.
        (h2 - v.iter().map(|x| x * x).sum::<f64>()).max(0.0)
    }
}

/// In-place Cholesky factorization K = L L^T of the leading n x n block, storing U = L^T in the
/// upper triangle (U(k, i) = L(i, k)) and zeroing the strict lower one; the padded rest is the
/// identity and stays so. In column-major storage, column i of U is row i of L, contiguous. The
/// operations and their order are those of the textbook row-oriented loop (each sum over k
/// increasing). Windows up to `FIXED_WINDOW` run a copy compiled for their n: the loops are then
/// unrolled, which matters because the short inner loops of varying length otherwise cost a
/// mispredicted branch each. `false` if the block is not positive definite.
fn cholesky_lower<Nn: Dim>(m: &mut OMatrix<f64, Nn, Nn>, n: usize) -> bool
where
    DefaultAllocator: Allocator<Nn, Nn>,
{
    let ld = m.nrows();
    let a = m.as_mut_slice();
    with_const_n!(n, cholesky_upper_n, cholesky_upper(a, ld, n), a, ld)
}

#[inline(always)]
fn cholesky_upper_n<const N: usize>(a: &mut [f64], ld: usize) -> bool {
    cholesky_upper(a, ld, N)
}

#[inline(always)]
fn cholesky_upper(a: &mut [f64], ld: usize, n: usize) -> bool {
    for j in 0..n {
        let cj = j * ld;
        let mut d = a[cj + j];
        for x in &a[cj..cj + j] {
            d -= x * x;
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let ljj = d.sqrt();
        a[cj + j] = ljj;
        // One division per column, not per entry.
        let inv = 1.0 / ljj;
        for i in j + 1..n {
            let ci = i * ld;
            // a(j, i) is K(i, j) by symmetry, and becomes U(j, i) = L(i, j).
            let mut s = a[ci + j];
            let (uj, ui) = (&a[cj..cj + j], &a[ci..ci + j]);
            for (x, y) in ui.iter().zip(uj) {
                s -= x * y;
            }
            a[ci + j] = s * inv;
        }
        for v in &mut a[cj + j + 1..cj + n] {
            *v = 0.0;
        }
    }
    true
}

/// Solves L x = b in place over the first b.len() rows (U = L^T from `cholesky_lower`).
fn forward_sub<Nn: Dim>(u: &OMatrix<f64, Nn, Nn>, b: &mut [f64])
where
    DefaultAllocator: Allocator<Nn, Nn>,
{
    let ld = u.nrows();
    let a = u.as_slice();
    with_const_n!(b.len(), forward_n, forward(a, ld, b), a, ld, b)
}

#[inline(always)]
fn forward_n<const N: usize>(a: &[f64], ld: usize, b: &mut [f64]) {
    forward(a, ld, &mut b[..N])
}

#[inline(always)]
fn forward(a: &[f64], ld: usize, b: &mut [f64]) {
    for i in 0..b.len() {
        let ci = i * ld;
        let (done, rest) = b.split_at_mut(i);
        let mut s = rest[0];
        for (x, y) in a[ci..ci + i].iter().zip(done.iter()) {
            s -= x * y;
        }
        rest[0] = s / a[ci + i];
    }
}

/// Solves L^T x = b in place over the first b.len() rows (U = L^T from `cholesky_lower`).
fn backward_sub<Nn: Dim>(u: &OMatrix<f64, Nn, Nn>, b: &mut [f64])
where
    DefaultAllocator: Allocator<Nn, Nn>,
{
    let ld = u.nrows();
    let a = u.as_slice();
    with_const_n!(b.len(), backward_n, backward(a, ld, b), a, ld, b)
}

#[inline(always)]
fn backward_n<const N: usize>(a: &[f64], ld: usize, b: &mut [f64]) {
    backward(a, ld, &mut b[..N])
}

#[inline(always)]
fn backward(a: &[f64], ld: usize, b: &mut [f64]) {
    for i in (0..b.len()).rev() {
        let mut s = b[i];
        for k in i + 1..b.len() {
            s -= a[k * ld + i] * b[k];
        }
        b[i] = s / a[i * ld + i];
    }
}

fn check_observations(t_obs: &[f64], n_rows: usize, y_name: &str) -> Result<()> {
    if t_obs.is_empty() {
        return Err(Error::invalid("t_obs", "at least one observation", "0"));
    }
    if n_rows != t_obs.len() {
        return Err(Error::invalid(
            y_name,
            format!("{} rows, one per entry of t_obs", t_obs.len()),
            format!("{n_rows} rows"),
        ));
    }
    check_finite("t_obs", t_obs.iter())
}

/// Largest window served by the allocation-free fixed-size path.
pub const FIXED_WINDOW: usize = 10;

/// GP prediction at `t_query` from observations `y_obs` (row-major n x D) at times `t_obs`:
/// returns (mean[D], var). Windows up to `FIXED_WINDOW` use a padded 10 x 10 factor.
pub fn gpr_predict(
    t_obs: &[f64],
    y_obs: &[f64],
    dims: usize,
    t_query: f64,
    hyper: GprHyper,
) -> Result<(Vec<f64>, f64)> {
    hyper.validate()?;
    if dims == 0 || y_obs.len() % dims != 0 {
        return Err(Error::invalid(
            "y_obs",
            "shape (n, D) with D >= 1",
            format!("{} values", y_obs.len()),
        ));
    }
    check_observations(t_obs, y_obs.len() / dims, "y_obs")?;
    check_finite("y_obs", y_obs.iter())?;
    check_finite("t_query", [t_query].iter())?;
    let mut mean = vec![0.0; dims];
    let y = |i: usize, d: usize| y_obs[i * dims + d];
    let var = if t_obs.len() <= FIXED_WINDOW {
        GprFactor::new(
            nalgebra::Const::<FIXED_WINDOW>,
            nalgebra::Dyn(dims),
            t_obs,
            y,
            hyper,
        )?
        .predict_into(t_query, &mut mean)
    } else {
        GprFactor::new(
            nalgebra::Dyn(t_obs.len()),
            nalgebra::Dyn(dims),
            t_obs,
            y,
            hyper,
        )?
        .predict_into(t_query, &mut mean)
    };
    Ok((mean, var))
}

/// Log marginal likelihood of one dimension's observations and its gradient with respect to
/// (h, l, s, noise): log p(y) = -1/2 y^T K^-1 y - 1/2 log|K| - n/2 log(2 pi), with
/// dlog p/dtheta = 1/2 tr((alpha alpha^T - K^-1) dK/dtheta). Dense and dynamic, so faer.
pub fn gpr_log_marginal_likelihood_grad(
    t_obs: &[f64],
    y: &[f64],
    hyper: GprHyper,
) -> Result<(f64, [f64; 4])> {
    use faer::linalg::solvers::{DenseSolveCore, Solve};
    use faer::{Mat, Side};
    hyper.validate()?;
    check_observations(t_obs, y.len(), "y")?;
    check_finite("y", y.iter())?;
    let n = t_obs.len();
    let GprHyper { h, l, s, noise } = hyper;
    let kmat = Mat::<f64>::from_fn(n, n, |i, j| {
        periodic_kernel(t_obs[i], t_obs[j], h, l, s) + if i == j { noise } else { 0.0 }
    });
    let llt = kmat
        .llt(Side::Lower)
        .map_err(|_| Error::NotPositiveDefinite {
            param: "K(t_obs, t_obs) + noise I".into(),
        })?;
    let yv = Mat::<f64>::from_fn(n, 1, |i, _| y[i]);
    let alpha = llt.solve(&yv);
    let lfac = llt.L();
    let mut logdet = 0.0;
    for i in 0..n {
        logdet += 2.0 * lfac[(i, i)].ln();
    }
    let mut quad = 0.0;
    for i in 0..n {
        quad += y[i] * alpha[(i, 0)];
    }
    let lml = -0.5 * quad - 0.5 * logdet - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    let kinv = llt.inverse();
    let mut grad = [0.0; 4];
    for i in 0..n {
        for j in 0..n {
            let wij = alpha[(i, 0)] * alpha[(j, 0)] - kinv[(i, j)];
            let tau = t_obs[i] - t_obs[j];
            let u = std::f64::consts::PI * tau / s;
            let kf = periodic_kernel(t_obs[i], t_obs[j], h, l, s);
            let sn = u.sin();
            grad[0] += wij * 2.0 * kf / h;
            grad[1] += wij * kf * 4.0 * sn * sn / (l * l * l);
            grad[2] +=
                wij * kf * (2.0 / (l * l)) * (2.0 * u).sin() * std::f64::consts::PI * tau / (s * s);
            if i == j {
                grad[3] += wij;
            }
        }
    }
    for g in &mut grad {
        *g *= 0.5;
    }
    Ok((lml, grad))
}

/// Log marginal likelihood only; see `gpr_log_marginal_likelihood_grad`.
pub fn gpr_log_marginal_likelihood(t_obs: &[f64], y: &[f64], hyper: GprHyper) -> Result<f64> {
    gpr_log_marginal_likelihood_grad(t_obs, y, hyper).map(|(v, _)| v)
}

/// Box bounds of the maximum-likelihood refit: amplitude h^2 and length scale l.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefitBounds {
    pub amp: (f64, f64),
    pub l: (f64, f64),
}

impl RefitBounds {
    pub fn validate(&self) -> Result<()> {
        for (name, (lo, hi)) in [("gpr_amp_bounds", self.amp), ("gpr_l_bounds", self.l)] {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
                return Err(Error::invalid(
                    name,
                    "finite bounds 0 < lo <= hi",
                    format!("({lo}, {hi})"),
                ));
            }
        }
        Ok(())
    }

    /// (lo, hi) of theta = (log h^2, log l).
    pub fn log_box(&self) -> ([f64; 2], [f64; 2]) {
        (
            [self.amp.0.ln(), self.l.0.ln()],
            [self.amp.1.ln(), self.l.1.ln()],
        )
    }
}

/// Largest window the refit handles (its matrices live on the stack).
pub const REFIT_MAX_N: usize = 32;

/// Negative log marginal likelihood of one dimension and its gradient with respect to
/// theta = (log h^2, log l), the noise (and the period s) held fixed; `None` when K is not
/// positive definite. Also leaves the Cholesky factor of K in `chol` and K^-1 y in `alpha`.
/// Scratch of the refit, allocated once per fit and reused by every evaluation (n x n blocks
/// are stored densely with stride n).
struct RefitWork {
    chol: [f64; REFIT_MAX_N * REFIT_MAX_N],
    rmat: [f64; REFIT_MAX_N * REFIT_MAX_N],
    dl: [f64; REFIT_MAX_N * REFIT_MAX_N],
    alpha: [f64; REFIT_MAX_N],
    col: [f64; REFIT_MAX_N],
    /// Spacing of the observation times when they are equispaced (the series data): the kernel
    /// then takes n values, one per lag, instead of n(n+1)/2.
    step: Option<f64>,
}

impl RefitWork {
    fn new() -> Box<Self> {
        Box::new(RefitWork {
            chol: [0.0; REFIT_MAX_N * REFIT_MAX_N],
            rmat: [0.0; REFIT_MAX_N * REFIT_MAX_N],
            dl: [0.0; REFIT_MAX_N * REFIT_MAX_N],
            alpha: [0.0; REFIT_MAX_N],
            col: [0.0; REFIT_MAX_N],
            step: None,
        })
    }
}

fn neg_lml_log(
    t: &[f64],
    y: &[f64],
    kernel: Kernel,
    hyper: &GprHyper,
    wk: &mut RefitWork,
) -> Option<(f64, [f64; 2])> {
    let RefitWork {
        chol,
        rmat,
        dl,
        alpha,
        col,
        step,
    } = wk;
    let n = t.len();
    let c = hyper.h * hyper.h;
    // dR/dlog l / R: tau^2 / l^2 (RBF) or 4 sin^2(pi tau / s) / l^2 (periodic).
    let l2 = hyper.l * hyper.l;
    let unit = |tau: f64| match kernel {
        Kernel::Rbf => ((-0.5 * tau * tau / l2).exp(), tau * tau / l2),
        Kernel::Periodic => {
            let sn = (std::f64::consts::PI * tau / hyper.s).sin();
            ((-2.0 * sn * sn / l2).exp(), 4.0 * sn * sn / l2)
        }
    };
    let mut lags = [(0.0, 0.0); REFIT_MAX_N];
    if let Some(h) = *step {
        for (q, v) in lags.iter_mut().enumerate().take(n) {
            *v = unit(q as f64 * h);
        }
    }
    for i in 0..n {
        for j in 0..=i {
            let (r, g) = match *step {
                Some(_) => lags[i - j],
                None => unit(t[i] - t[j]),
            };
            rmat[i * n + j] = r;
            rmat[j * n + i] = r;
            dl[i * n + j] = g;
            dl[j * n + i] = g;
            let kv = c * r + if i == j { hyper.noise } else { 0.0 };
            chol[i * n + j] = kv;
            chol[j * n + i] = kv;
        }
    }
    // In-place lower Cholesky.
    for j in 0..n {
        let mut d = chol[j * n + j];
        for k in 0..j {
            d -= chol[j * n + k] * chol[j * n + k];
        }
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let ljj = d.sqrt();
        chol[j * n + j] = ljj;
        for i in j + 1..n {
            let mut s = chol[i * n + j];
            for k in 0..j {
                s -= chol[i * n + k] * chol[j * n + k];
            }
            chol[i * n + j] = s / ljj;
        }
    }
    let lsolve = |b: &mut [f64]| {
        for i in 0..n {
            let mut s = b[i];
            for k in 0..i {
                s -= chol[i * n + k] * b[k];
            }
            b[i] = s / chol[i * n + i];
        }
    };
    let ltsolve = |b: &mut [f64]| {
        for i in (0..n).rev() {
            let mut s = b[i];
            for k in i + 1..n {
                s -= chol[k * n + i] * b[k];
            }
            b[i] = s / chol[i * n + i];
        }
    };
    alpha[..n].copy_from_slice(y);
    lsolve(&mut alpha[..n]);
    ltsolve(&mut alpha[..n]);
    let mut logdet = 0.0;
    let mut quad = 0.0;
    for i in 0..n {
        logdet += 2.0 * chol[i * n + i].ln();
        quad += y[i] * alpha[i];
    }
    let f = 0.5 * quad + 0.5 * logdet + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    // K^-1 column by column; 0.5 tr((alpha alpha^T - K^-1) dK/dtheta_j), with
    // dK/dlog h^2 = c R and dK/dlog l = c R .* dl.
    let mut grad = [0.0; 2];
    for j in 0..n {
        col[..n].iter_mut().for_each(|v| *v = 0.0);
        col[j] = 1.0;
        lsolve(&mut col[..n]);
        ltsolve(&mut col[..n]);
        for i in 0..n {
            let w = alpha[i] * alpha[j] - col[i];
            let kr = c * rmat[i * n + j];
            grad[0] += w * kr;
            grad[1] += w * kr * dl[i * n + j];
        }
    }
    if !f.is_finite() || !grad[0].is_finite() || !grad[1].is_finite() {
        return None;
    }
    Some((f, [-0.5 * grad[0], -0.5 * grad[1]]))
}

/// Iteration cap and tolerances of the projected BFGS of the refit (scipy L-BFGS-B's defaults
/// for the gradient and the relative decrease, with a 100-iteration cap).
const REFIT_MAX_ITER: usize = 100;
const REFIT_PGTOL: f64 = 1e-5;
const REFIT_FTOL: f64 = 1e7 * f64::EPSILON;

/// One local maximization of the LML from `theta0` (log space) by projected BFGS with Armijo
/// backtracking inside the box; returns (negative LML, theta) at the end point.
#[allow(clippy::too_many_arguments)]
fn refit_local(
    wk: &mut RefitWork,
    t: &[f64],
    y: &[f64],
    kernel: Kernel,
    base: &GprHyper,
    lo: [f64; 2],
    hi: [f64; 2],
    theta0: [f64; 2],
) -> Option<(f64, [f64; 2])> {
    let hyper_at = |th: &[f64; 2]| GprHyper {
        h: (0.5 * th[0]).exp(),
        l: th[1].exp(),
        ..*base
    };
    let clip = |th: [f64; 2]| [th[0].max(lo[0]).min(hi[0]), th[1].max(lo[1]).min(hi[1])];
    let mut th = clip(theta0);
    let (mut f, mut g) = neg_lml_log(t, y, kernel, &hyper_at(&th), wk)?;
    // Inverse-Hessian approximation, row-major 2 x 2.
    let mut hm = [1.0, 0.0, 0.0, 1.0];
    for _ in 0..REFIT_MAX_ITER {
        // Projected gradient: components pushing out of the box at an active bound are zero.
        let mut pg = g;
        let mut free = [true; 2];
        for i in 0..2 {
            if (th[i] <= lo[i] && g[i] > 0.0) || (th[i] >= hi[i] && g[i] < 0.0) {
                pg[i] = 0.0;
                free[i] = false;
            }
        }
        if pg[0].abs().max(pg[1].abs()) < REFIT_PGTOL {
            break;
        }
        let mut d = [
            -(hm[0] * pg[0] + hm[1] * pg[1]),
            -(hm[2] * pg[0] + hm[3] * pg[1]),
        ];
        for i in 0..2 {
            if !free[i] {
                d[i] = 0.0;
            }
        }
        if d[0] * pg[0] + d[1] * pg[1] >= 0.0 {
            hm = [1.0, 0.0, 0.0, 1.0];
            d = [-pg[0], -pg[1]];
        }
        // Steps longer than 5 in log space are never useful and can overflow the kernel.
        let dn = d[0].abs().max(d[1].abs());
        let mut step = if dn > 5.0 { 5.0 / dn } else { 1.0 };
        let mut accepted = None;
        for _ in 0..40 {
            let cand = clip([th[0] + step * d[0], th[1] + step * d[1]]);
            let dec = g[0] * (cand[0] - th[0]) + g[1] * (cand[1] - th[1]);
            if let Some((fc, gc)) = neg_lml_log(t, y, kernel, &hyper_at(&cand), wk) {
                if fc <= f + 1e-4 * dec {
                    accepted = Some((cand, fc, gc));
                    break;
                }
            }
            step *= 0.5;
        }
        let Some((cand, fc, gc)) = accepted else {
            break;
        };
        let s = [cand[0] - th[0], cand[1] - th[1]];
        let yv = [gc[0] - g[0], gc[1] - g[1]];
        let sy = s[0] * yv[0] + s[1] * yv[1];
        let rel = (f - fc) / f.abs().max(fc.abs()).max(1.0);
        th = cand;
        let f_old = f;
        f = fc;
        g = gc;
        if sy > 1e-10 {
            // BFGS update of the inverse Hessian: (I - rho s y^T) H (I - rho y s^T) + rho s s^T.
            let rho = 1.0 / sy;
            let hy = [hm[0] * yv[0] + hm[1] * yv[1], hm[2] * yv[0] + hm[3] * yv[1]];
            let yhy = yv[0] * hy[0] + yv[1] * hy[1];
            for i in 0..2 {
                for j in 0..2 {
                    hm[i * 2 + j] +=
                        rho * ((1.0 + rho * yhy) * s[i] * s[j] - hy[i] * s[j] - s[i] * hy[j]);
                }
            }
        }
        if rel.abs() <= REFIT_FTOL && f <= f_old {
            break;
        }
    }
    Some((f, th))
}

/// Bounded maximum-likelihood hyperparameters (h, l) of one dimension's observations, the noise
/// (and the periodic kernel's s) fixed at `base`'s: a local projected-BFGS maximization of the
/// log marginal likelihood over theta = (log h^2, log l) from `base` (clipped into the box) and
/// from each of `starts` (points of the log box, e.g. uniform draws), keeping the best. This is
/// scikit-learn's `GaussianProcessRegressor(ConstantKernel * RBF, n_restarts_optimizer=len(starts))`
/// fit. Returns the hyperparameters and their log marginal likelihood, or `base` and NaN if the
/// kernel matrix could not be factored at any start.
pub fn gpr_fit_ml(
    t: &[f64],
    y: &[f64],
    kernel: Kernel,
    base: GprHyper,
    bounds: RefitBounds,
    starts: &[[f64; 2]],
) -> Result<(GprHyper, f64)> {
    base.validate()?;
    bounds.validate()?;
    check_observations(t, y.len(), "y")?;
    if t.len() > REFIT_MAX_N {
        return Err(Error::invalid(
            "t_obs",
            format!("at most {REFIT_MAX_N} observations for the refit"),
            format!("{}", t.len()),
        ));
    }
    check_finite("y", y.iter())?;
    for s in starts {
        check_finite("starts", s.iter())?;
    }
    Ok(gpr_fit_ml_unchecked(t, y, kernel, base, bounds, starts))
}

/// [`gpr_fit_ml`] on validated inputs (the simulator's per-slot refit).
pub fn gpr_fit_ml_unchecked(
    t: &[f64],
    y: &[f64],
    kernel: Kernel,
    base: GprHyper,
    bounds: RefitBounds,
    starts: &[[f64; 2]],
) -> (GprHyper, f64) {
    let (lo, hi) = bounds.log_box();
    let first = [(base.h * base.h).ln(), base.l.ln()];
    let mut best: Option<(f64, [f64; 2])> = None;
    let mut wk = RefitWork::new();
    let h = if t.len() > 1 { t[1] - t[0] } else { 0.0 };
    wk.step = t.windows(2).all(|w| w[1] - w[0] == h).then_some(h);
    for th0 in std::iter::once(&first).chain(starts.iter()) {
        if let Some((f, th)) = refit_local(&mut wk, t, y, kernel, &base, lo, hi, *th0) {
            // Starts that reach the same optimum agree only to the stopping tolerance: a later
            // start wins only by more than it, so the choice does not hang on round-off (the
            // likelihood can be flat in l, e.g. with one observation).
            if best.is_none_or(|(bf, _)| f < bf - REFIT_FTOL * bf.abs().max(1.0)) {
                best = Some((f, th));
            }
        }
    }
    match best {
        Some((f, th)) => (
            GprHyper {
                h: (0.5 * th[0]).exp(),
                l: th[1].exp(),
                ..base
            },
            -f,
        ),
        None => (base, f64::NAN),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HP: GprHyper = GprHyper {
        h: 1.3,
        l: 0.8,
        s: 17.0,
        noise: 0.05,
    };

    #[test]
    fn padded_and_dynamic_factors_agree() {
        let t = [0.0, 3.0, 4.0, 9.0];
        let y = [0.1, -0.2, 0.4, 0.3, -0.5, 0.9, 1.0, 0.0];
        let yf = |i: usize, d: usize| y[i * 2 + d];
        let fixed =
            GprFactor::new(nalgebra::Const::<10>, nalgebra::Const::<2>, &t, yf, HP).unwrap();
        let dynf = GprFactor::new(nalgebra::Dyn(4), nalgebra::Dyn(2), &t, yf, HP).unwrap();
        let (mut m1, mut m2) = ([0.0; 2], [0.0; 2]);
        let v1 = fixed.predict_into(11.0, &mut m1);
        let v2 = dynf.predict_into(11.0, &mut m2);
        assert!(
            (v1 - v2).abs() < 1e-13
                && (m1[0] - m2[0]).abs() < 1e-13
                && (m1[1] - m2[1]).abs() < 1e-13
        );
    }

    /// The equispaced path (Toeplitz matrix, sines by rotation) against the posterior computed
    /// from its definition: a dense kernel matrix of `periodic_kernel` entries and nalgebra's
    /// Cholesky. The rotation adds about i ulp to the i-th sine; cond(K + noise I) <= 1 + n h^2 /
    /// noise ~ 400 here, so 1e-11 on O(1) means and variances is a bound with room, not a fit.
    #[test]
    fn equispaced_factor_matches_the_dense_posterior() {
        for (t0, dt) in [(0.0, 1.0), (1000.0, 6.0), (37.5, 0.25), (-20.0, 3.0)] {
            let t: Vec<f64> = (0..10).map(|i| t0 + dt * i as f64).collect();
            let y: Vec<f64> = (0..20).map(|k| (0.37 * k as f64).sin()).collect();
            let yf = |i: usize, d: usize| y[i * 2 + d];
            let f =
                GprFactor::new(nalgebra::Const::<10>, nalgebra::Const::<2>, &t, yf, HP).unwrap();
            let kf = |a: f64, b: f64| periodic_kernel(a, b, HP.h, HP.l, HP.s);
            let k = nalgebra::DMatrix::from_fn(10, 10, |i, j| {
                kf(t[i], t[j]) + if i == j { HP.noise } else { 0.0 }
            });
            let chol = k.cholesky().unwrap();
            for tq in [t0 + 10.0 * dt, t0 + 2.5 * dt, t[3]] {
                let r = nalgebra::DVector::from_fn(10, |i, _| kf(tq, t[i]));
                let kr = chol.solve(&r);
                let mut mean = [0.0; 2];
                let var = f.predict_into(tq, &mut mean);
                for (d, m) in mean.iter().enumerate() {
                    let yd = nalgebra::DVector::from_fn(10, |i, _| y[i * 2 + d]);
                    assert!(
                        (m - kr.dot(&yd)).abs() < 1e-11,
                        "t0={t0} dt={dt} tq={tq} d={d}"
                    );
                }
                let want = (HP.h * HP.h - r.dot(&kr)).max(0.0);
                assert!(
                    (var - want).abs() < 1e-11,
                    "t0={t0} dt={dt} tq={tq}: {var} vs {want}"
                );
            }
        }
    }

    #[test]
    fn lml_gradient_matches_finite_differences() {
        let t: Vec<f64> = (0..15).map(|i| i as f64 * 1.7).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|&x| (0.3 * x).sin() + 0.1 * (x * 1.3).cos())
            .collect();
        let (_, g) = gpr_log_marginal_likelihood_grad(&t, &y, HP).unwrap();
        let base = [HP.h, HP.l, HP.s, HP.noise];
        for k in 0..4 {
            let step = 1e-6 * base[k];
            let mut p = base;
            let mut m = base;
            p[k] += step;
            m[k] -= step;
            let mk = |v: [f64; 4]| GprHyper {
                h: v[0],
                l: v[1],
                s: v[2],
                noise: v[3],
            };
            let fp = gpr_log_marginal_likelihood(&t, &y, mk(p)).unwrap();
            let fm = gpr_log_marginal_likelihood(&t, &y, mk(m)).unwrap();
            let fd = (fp - fm) / (2.0 * step);
            assert!(
                (fd - g[k]).abs() < 1e-5 * (1.0 + g[k].abs()),
                "k={k}: fd {fd} vs {}",
                g[k]
            );
        }
    }

    #[test]
    fn refit_gradient_matches_finite_differences() {
        let t = [3.0, 4.0, 5.0, 6.0, 7.0];
        let y = [0.3, -0.1, 0.4, 0.2, -0.3];
        for kernel in [Kernel::Rbf, Kernel::Periodic] {
            let mut wk = RefitWork::new();
            let at = |th: [f64; 2]| GprHyper {
                h: (0.5 * th[0]).exp(),
                l: th[1].exp(),
                ..HP
            };
            let th = [0.2, 0.4];
            let (_, g) = neg_lml_log(&t, &y, kernel, &at(th), &mut wk).unwrap();
            for k in 0..2 {
                let (mut p, mut m) = (th, th);
                p[k] += 1e-6;
                m[k] -= 1e-6;
                let fp = neg_lml_log(&t, &y, kernel, &at(p), &mut wk).unwrap().0;
                let fm = neg_lml_log(&t, &y, kernel, &at(m), &mut wk).unwrap().0;
                let fd = (fp - fm) / 2e-6;
                assert!(
                    (fd - g[k]).abs() < 1e-6 * (1.0 + g[k].abs()),
                    "{kernel:?} {k}: {fd} vs {}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn refit_never_lowers_the_likelihood_of_its_start() {
        let t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [0.1, 0.5, 0.8, 0.9, 0.7, 0.3];
        let bounds = RefitBounds {
            amp: (1e-5, 1e5),
            l: (1e-2, 1e2),
        };
        let base = GprHyper {
            h: 1.0,
            l: 1.0,
            s: 1.0,
            noise: 1e-6,
        };
        let (fit, lml) = gpr_fit_ml(&t, &y, Kernel::Rbf, base, bounds, &[[2.0, -3.0]]).unwrap();
        let mut wk = RefitWork::new();
        let f0 = neg_lml_log(&t, &y, Kernel::Rbf, &base, &mut wk).unwrap().0;
        assert!(
            lml >= -f0 && fit.l > 1.0,
            "lml {lml} vs start {}, l {}",
            -f0,
            fit.l
        );
        assert!(fit.l <= 1e2 * (1.0 + 1e-12) && fit.h * fit.h >= 1e-5 * (1.0 - 1e-12));
    }

    #[test]
    fn rbf_factor_matches_its_kernel() {
        let t = [0.0, 2.0, 3.5];
        let y = [1.0, -0.5, 0.25];
        let f = GprFactor::with_kernel(
            nalgebra::Const::<10>,
            nalgebra::Const::<1>,
            &t,
            |i, _| y[i],
            HP,
            Kernel::Rbf,
        )
        .unwrap();
        let mut m = [0.0];
        // At an observation time with tiny noise the posterior interpolates.
        let tiny = GprHyper { noise: 1e-12, ..HP };
        let g = GprFactor::with_kernel(
            nalgebra::Const::<10>,
            nalgebra::Const::<1>,
            &t,
            |i, _| y[i],
            tiny,
            Kernel::Rbf,
        )
        .unwrap();
        let v = g.predict_into(2.0, &mut m);
        assert!((m[0] + 0.5).abs() < 1e-6 && v < 1e-6);
        let v_far = f.predict_into(1e4, &mut m);
        assert!(m[0].abs() < 1e-12 && (v_far - HP.h * HP.h).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_hyperparameters() {
        let bad = GprHyper { h: -1.0, ..HP };
        assert!(matches!(
            gpr_predict(&[0.0], &[1.0], 1, 1.0, bad),
            Err(Error::InvalidInput { .. })
        ));
        assert!(gpr_predict(&[], &[], 1, 1.0, HP).is_err());
    }
}
