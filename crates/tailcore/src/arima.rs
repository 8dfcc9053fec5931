//! ARIMA(p, d, q) one-step prediction (variants V2, V3): conditional-sum-of-squares fit by
//! Levenberg-Marquardt with the exact Jacobian of the residual recursion.
//!
//! Model on the d-times differenced series z:
//! z_t = c + sum_i phi_i z_{t-i} + e_t + sum_j theta_j e_{t-j}, with e_t = 0 for t < p.
//! Parameters are ordered [c, phi_1..phi_p, theta_1..theta_q]; the fit stays in the stationary and
//! invertible region (`admissible`), starting from c = mean(z), phi = theta = 0 or a warm start.

use crate::error::{check_finite, Error, Result};

/// `$go!(P, Q)` for the (p, q) of `$order` with a specialised pass (p, q <= MAX_FAST_ORDER), as
/// compile-time literals; `$other` for every other order.
macro_rules! match_fast_order {
    ($order:expr, $go:ident, $other:expr) => {
        match ($order.p, $order.q) {
            (0, 0) => $go!(0, 0),
            (0, 1) => $go!(0, 1),
            (0, 2) => $go!(0, 2),
            (1, 0) => $go!(1, 0),
            (1, 1) => $go!(1, 1),
            (1, 2) => $go!(1, 2),
            (2, 0) => $go!(2, 0),
            (2, 1) => $go!(2, 1),
            (2, 2) => $go!(2, 2),
            _ => $other,
        }
    };
}

mod lanes;
pub use lanes::{
    arima_fit_forecast_batch, arima_fit_forecast_batch_with, BatchWorkspace, Fitted, Lanes,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArimaOrder {
    pub p: usize,
    pub d: usize,
    pub q: usize,
}

impl ArimaOrder {
    pub fn n_params(&self) -> usize {
        1 + self.p + self.q
    }
    /// Fewer points than this and the predictor holds the last value (docs/design.md, decision 4).
    pub fn min_points(&self) -> usize {
        self.p + self.d + self.q + 2
    }
}

/// Levenberg-Marquardt settings; fixed so that the Rust core and the numpy reference take the
/// same steps.
pub const MAX_ITER: usize = 20;
/// Iteration cap of a warm-started fit.
pub const MAX_ITER_WARM: usize = 4;
const MAX_TRIES: usize = 8;
const REL_TOL: f64 = 1e-8;

/// Reusable buffers, so the simulator's per-slot fits do not allocate.
#[derive(Debug, Clone, Default)]
pub struct ArimaWorkspace {
    z: Vec<f64>,
    e: Vec<f64>,
    jac: Vec<f64>,
    trial: Vec<f64>,
    e_trial: Vec<f64>,
    normal: Vec<f64>,
    jtj: Vec<f64>,
    grad: Vec<f64>,
    jtj_trial: Vec<f64>,
    grad_trial: Vec<f64>,
    delta: Vec<f64>,
}

fn difference_into(y: &[f64], d: usize, out: &mut Vec<f64>) {
    out.clear();
    out.extend_from_slice(y);
    for _ in 0..d {
        for i in 0..out.len().saturating_sub(1) {
            out[i] = out[i + 1] - out[i];
        }
        out.pop();
    }
}

/// e_t = z_t - c - sum_i phi_i z_{t-1-i} - sum_{j < t-p} theta_j e_{t-1-j} (p = phi.len()).
#[inline(always)]
fn residual_at(z: &[f64], e: &[f64], t: usize, c: f64, phi: &[f64], theta: &[f64]) -> f64 {
    let p = phi.len();
    let mut et = z[t] - c;
    for (ph, zv) in phi.iter().zip(z[t - p..t].iter().rev()) {
        et -= ph * zv;
    }
    let jmax = theta.len().min(t - p);
    for (th, ev) in theta[..jmax].iter().zip(e[t - jmax..t].iter().rev()) {
        et -= th * ev;
    }
    et
}

/// The direct part of de_t/dparam_k (before the feedback through earlier residuals): -1 for c,
/// -z_{t-k} for phi_k, -e_{t-1-j} for theta_j (0 before the recursion has that residual).
#[inline(always)]
fn direct_partial(k: usize, p: usize, z: &[f64], e: &[f64], t: usize) -> f64 {
    if k == 0 {
        -1.0
    } else if k <= p {
        -z[t - k]
    } else {
        let j = k - 1 - p;
        if j < t - p {
            -e[t - 1 - j]
        } else {
            0.0
        }
    }
}

/// Residuals e (and, if `jac` is given, de/dparams, row-major len x n_params) of the CSS recursion.
/// Returns the sum of squares over t >= p. e_{t-1-j} enters only for t - 1 - j >= p (j < t - p).
fn residuals(
    z: &[f64],
    order: ArimaOrder,
    params: &[f64],
    e: &mut Vec<f64>,
    jac: Option<&mut Vec<f64>>,
) -> f64 {
    let (p, q) = (order.p, order.q);
    let np = order.n_params();
    let n = z.len();
    e.clear();
    e.resize(n, 0.0);
    let c = params[0];
    let phi = &params[1..1 + p];
    let theta = &params[1 + p..1 + p + q];
    let step = |z: &[f64], e: &[f64], t: usize| residual_at(z, e, t, c, phi, theta);
    let mut sse = 0.0;
    match jac {
        None => {
            for t in p..n {
                let et = step(z, e, t);
                e[t] = et;
                sse += et * et;
            }
        }
        Some(jm) => {
            jm.clear();
            jm.resize(n * np, 0.0);
            for t in p..n {
                let jmax = q.min(t - p);
                let et = step(z, e, t);
                e[t] = et;
                sse += et * et;
                let (past, cur) = jm.split_at_mut(t * np);
                let row = &mut cur[..np];
                for (k, rk) in row.iter_mut().enumerate() {
                    let mut dk = direct_partial(k, p, z, e, t);
                    for (jj, th) in theta[..jmax].iter().enumerate() {
                        dk -= th * past[(t - 1 - jj) * np + k];
                    }
                    *rk = dk;
                }
            }
        }
    }
    sse
}

/// `residuals` with the Jacobian, also accumulating the Gauss-Newton normal equations J^T J and
/// -J^T e over t >= p in one pass (each entry summed in increasing t, like the reference).
fn residuals_normal(
    z: &[f64],
    order: ArimaOrder,
    params: &[f64],
    e: &mut Vec<f64>,
    jac: &mut Vec<f64>,
    jtj: &mut Vec<f64>,
    grad: &mut Vec<f64>,
) -> f64 {
    let np = order.n_params();
    let sse = residuals(z, order, params, e, Some(jac));
    jtj.clear();
    jtj.resize(np * np, 0.0);
    grad.clear();
    grad.resize(np, 0.0);
    for t in order.p..z.len() {
        let row = &jac[t * np..(t + 1) * np];
        let et = e[t];
        for k in 0..np {
            grad[k] += row[k] * et;
            for l in k..np {
                jtj[k * np + l] += row[k] * row[l];
            }
        }
    }
    for k in 0..np {
        grad[k] = -grad[k];
        for l in 0..k {
            jtj[k * np + l] = jtj[l * np + k];
        }
    }
    sse
}

/// Largest p and q with a specialised residual pass (`pass_pq`); larger orders use `residuals`.
pub const MAX_FAST_ORDER: usize = 2;
/// Parameters of the largest order with a specialised pass.
pub const FAST_NP: usize = 1 + 2 * MAX_FAST_ORDER;

/// Whether (p, q) has a specialised pass (and a lane-parallel batch fit).
pub fn pass_fast_order(order: ArimaOrder) -> bool {
    order.p <= MAX_FAST_ORDER && order.q <= MAX_FAST_ORDER
}

/// The residual recursion for compile-time P and Q, with the same operations in the same order as
/// `residuals` (+ `residuals_normal` when `JAC`), so the results are bit-identical. The Jacobian
/// is not stored: only its last Q rows are kept (a ring), and J^T J and -J^T e are accumulated as
/// each row is formed. The loop-carried values then live in registers, which is what makes the
/// warm per-slot refits of V2/V3 cheap (issue 10).
#[inline(always)]
fn pass_pq<const P: usize, const Q: usize, const JAC: bool>(
    z: &[f64],
    params: &[f64],
    e: &mut Vec<f64>,
    jtj: &mut [f64],
    grad: &mut [f64],
) -> f64 {
    let np = 1 + P + Q;
    let n = z.len();
    e.clear();
    e.resize(n, 0.0);
    let c = params[0];
    let mut phi = [0.0; MAX_FAST_ORDER];
    let mut theta = [0.0; MAX_FAST_ORDER];
    phi[..P].copy_from_slice(&params[1..1 + P]);
    theta[..Q].copy_from_slice(&params[1 + P..1 + P + Q]);
    // rows[j] is the Jacobian row of t - 1 - j.
    let mut rows = [[0.0; FAST_NP]; MAX_FAST_ORDER];
    let mut acc = [0.0; FAST_NP * FAST_NP];
    let mut g = [0.0; FAST_NP];
    let mut sse = 0.0;
    for t in P..n {
        let jmax = Q.min(t - P);
        let mut et = z[t] - c;
        for i in 0..P {
            et -= phi[i] * z[t - 1 - i];
        }
        for j in 0..jmax {
            et -= theta[j] * e[t - 1 - j];
        }
        e[t] = et;
        sse += et * et;
        if JAC {
            let mut row = [0.0; FAST_NP];
            for (k, rk) in row.iter_mut().enumerate().take(np) {
                let mut dk = direct_partial(k, P, z, e, t);
                for jj in 0..jmax {
                    dk -= theta[jj] * rows[jj][k];
                }
                *rk = dk;
            }
            for k in 0..np {
                g[k] += row[k] * et;
                for l in k..np {
                    acc[k * FAST_NP + l] += row[k] * row[l];
                }
            }
            if Q > 0 {
                for j in (1..Q).rev() {
                    rows[j] = rows[j - 1];
                }
                rows[0] = row;
            }
        }
    }
    if JAC {
        for k in 0..np {
            grad[k] = -g[k];
            for l in k..np {
                jtj[k * np + l] = acc[k * FAST_NP + l];
                jtj[l * np + k] = acc[k * FAST_NP + l];
            }
        }
    }
    sse
}

/// Dispatches (p, q) to its specialised pass; `None` when the order has no fast path.
fn pass_fast<const JAC: bool>(
    z: &[f64],
    order: ArimaOrder,
    params: &[f64],
    e: &mut Vec<f64>,
    jtj: &mut [f64],
    grad: &mut [f64],
) -> Option<f64> {
    macro_rules! go {
        ($p:literal, $q:literal) => {
            Some(pass_pq::<$p, $q, JAC>(z, params, e, jtj, grad))
        };
    }
    match_fast_order!(order, go, None)
}

/// The residual pass with the normal equations (J^T J into `jtj`, -J^T e into `grad`, both
/// resized to the order), by the specialised pass when there is one.
fn normal_pass(
    z: &[f64],
    order: ArimaOrder,
    params: &[f64],
    e: &mut Vec<f64>,
    jac: &mut Vec<f64>,
    jtj: &mut Vec<f64>,
    grad: &mut Vec<f64>,
) -> f64 {
    let np = order.n_params();
    jtj.resize(np * np, 0.0);
    grad.resize(np, 0.0);
    match pass_fast::<true>(z, order, params, e, jtj, grad) {
        Some(sse) => sse,
        None => residuals_normal(z, order, params, e, jac, jtj, grad),
    }
}

/// The residual pass alone (residuals into `e`), returning the sum of squares.
fn sse_pass(z: &[f64], order: ArimaOrder, params: &[f64], e: &mut Vec<f64>) -> f64 {
    match pass_fast::<false>(z, order, params, e, &mut [], &mut []) {
        Some(sse) => sse,
        None => residuals(z, order, params, e, None),
    }
}

/// Stationary AR part and invertible MA part: the companion matrices of phi and of -theta are
/// Schur stable. The fit only accepts steps inside this region (as statsmodels' ARIMA enforces by
/// default), so the one-step forecasts fed back into the series cannot explode.
pub fn admissible(params: &[f64], order: ArimaOrder) -> bool {
    let (p, q) = (order.p, order.q);
    let stable = |coef: &[f64], sign: f64| -> bool {
        let n = coef.len();
        match n {
            0 => true,
            1 => coef[0].abs() < 1.0,
            _ => {
                let c = nalgebra::DMatrix::from_fn(n, n, |i, j| {
                    if i == 0 {
                        sign * coef[j]
                    } else if i == j + 1 {
                        1.0
                    } else {
                        0.0
                    }
                });
                crate::lyapunov::is_schur_stable(&c)
            }
        }
    };
    params.iter().all(|v| v.is_finite())
        && stable(&params[1..1 + p], 1.0)
        && stable(&params[1 + p..1 + p + q], -1.0)
}

/// Solves the small SPD system a x = b (n x n, row-major) by Cholesky; `false` if not SPD.
fn cholesky_solve(a: &mut [f64], b: &[f64], x: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut s = a[j * n + j];
        for k in 0..j {
            s -= a[j * n + k] * a[j * n + k];
        }
        if s.is_nan() || s <= 0.0 || !s.is_finite() {
            return false;
        }
        let ljj = s.sqrt();
        a[j * n + j] = ljj;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / ljj;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * x[k];
        }
        x[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in i + 1..n {
            s -= a[k * n + i] * x[k];
        }
        x[i] = s / a[i * n + i];
    }
    true
}

fn validate(y: &[f64], order: ArimaOrder) -> Result<()> {
    check_finite("y", y.iter())?;
    if y.len() < order.min_points() {
        return Err(Error::invalid(
            "y",
            format!(
                "at least p+d+q+2 = {} points for order {:?}",
                order.min_points(),
                (order.p, order.d, order.q)
            ),
            format!("{} points", y.len()),
        ));
    }
    Ok(())
}

/// CSS fit of ARIMA(p, d, q) to `y`, starting from `init` (warm start) or from
/// c = mean(z), phi = theta = 0. Returns [c, phi.., theta..] and the residual variance.
pub fn arima_fit_ws(
    y: &[f64],
    order: ArimaOrder,
    init: Option<&[f64]>,
    ws: &mut ArimaWorkspace,
) -> (Vec<f64>, f64) {
    let np = order.n_params();
    difference_into(y, order.d, &mut ws.z);
    let z = std::mem::take(&mut ws.z);
    let warm = matches!(init, Some(v) if v.len() == np && admissible(v, order));
    let mut params: Vec<f64> = match init {
        Some(v) if warm => v.to_vec(),
        _ => {
            let mut v = vec![0.0; np];
            v[0] = z.iter().sum::<f64>() / z.len() as f64;
            v
        }
    };
    let mut sse = normal_pass(
        &z,
        order,
        &params,
        &mut ws.e,
        &mut ws.jac,
        &mut ws.jtj,
        &mut ws.grad,
    );
    let mut lambda = 1e-3;
    ws.trial.resize(np, 0.0);
    ws.normal.resize(np * np, 0.0);
    ws.delta.resize(np, 0.0);
    // A warm start is already near the optimum of the shifted window: a few steps track it.
    let max_iter = if warm { MAX_ITER_WARM } else { MAX_ITER };
    for it in 0..max_iter {
        // The last iteration's trial ends the fit whatever it gives, so its normal equations
        // would never be read: its pass computes the residuals alone (the same operations for
        // them, so the same bits), a quarter of a full pass's work.
        let last = it + 1 == max_iter;
        if !sse.is_finite() {
            break;
        }
        let mut accepted = None;
        for _ in 0..MAX_TRIES {
            ws.normal.copy_from_slice(&ws.jtj);
            for k in 0..np {
                ws.normal[k * np + k] += lambda * (ws.jtj[k * np + k] + 1e-12);
            }
            if cholesky_solve(&mut ws.normal, &ws.grad, &mut ws.delta, np) {
                for ((t, p), d) in ws.trial.iter_mut().zip(&params).zip(&ws.delta) {
                    *t = p + d;
                }
                // Evaluated with its normal equations: an accepted trial then needs no second
                // pass (the iterates are those of evaluating the sum of squares alone).
                let s_new = if !admissible(&ws.trial, order) {
                    f64::INFINITY
                } else if last {
                    sse_pass(&z, order, &ws.trial, &mut ws.e_trial)
                } else {
                    normal_pass(
                        &z,
                        order,
                        &ws.trial,
                        &mut ws.e_trial,
                        &mut ws.jac,
                        &mut ws.jtj_trial,
                        &mut ws.grad_trial,
                    )
                };
                if s_new.is_finite() && s_new < sse {
                    accepted = Some(s_new);
                    lambda = (lambda / 10.0).max(1e-12);
                    break;
                }
            }
            lambda *= 10.0;
        }
        let Some(s_new) = accepted else {
            break;
        };
        params.copy_from_slice(&ws.trial);
        std::mem::swap(&mut ws.e, &mut ws.e_trial);
        std::mem::swap(&mut ws.jtj, &mut ws.jtj_trial);
        std::mem::swap(&mut ws.grad, &mut ws.grad_trial);
        let improvement = sse - s_new;
        sse = s_new;
        if improvement <= REL_TOL * sse.max(1e-300) {
            break;
        }
    }
    // ws.e now holds the residuals of the returned parameters (trials write to e_trial).
    let dof = (z.len() - order.p).max(1) as f64;
    ws.z = z;
    (params, sse / dof)
}

/// One-step-ahead forecast of y from fitted parameters: the forecast of z is undifferenced with
/// y_n = z_n - sum_{k=1..d} (-1)^k C(d, k) y_{n-k}.
pub fn arima_forecast_ws(
    y: &[f64],
    order: ArimaOrder,
    params: &[f64],
    ws: &mut ArimaWorkspace,
) -> f64 {
    difference_into(y, order.d, &mut ws.z);
    let z = std::mem::take(&mut ws.z);
    sse_pass(&z, order, params, &mut ws.e);
    ws.z = z;
    forecast_from_residuals(y, order, params, ws)
}

/// Fit (warm-started from `init`) and forecast one step in one go, reusing the fit's residuals:
/// returns (params, residual variance, forecast); the same numbers as `arima_fit_ws` followed by
/// `arima_forecast_ws`.
pub fn arima_fit_forecast_ws(
    y: &[f64],
    order: ArimaOrder,
    init: Option<&[f64]>,
    ws: &mut ArimaWorkspace,
) -> (Vec<f64>, f64, f64) {
    let (params, sigma2) = arima_fit_ws(y, order, init, ws);
    difference_into(y, order.d, &mut ws.z);
    let f = forecast_from_residuals(y, order, &params, ws);
    (params, sigma2, f)
}

/// The forecast from the differenced series in `ws.z` and the residuals in `ws.e`.
fn forecast_from_residuals(
    y: &[f64],
    order: ArimaOrder,
    params: &[f64],
    ws: &mut ArimaWorkspace,
) -> f64 {
    let n = ws.z.len();
    let (z, e) = (&ws.z, &ws.e);
    forecast_value(y, order, params, n, |i| z[n - 1 - i], |j| e[n - 1 - j])
}

/// The one-step forecast of y from the last values of z (`z_back(i)` = z_{n-1-i}, i < p) and of
/// the residuals (`e_back(j)` = e_{n-1-j}, read only where n-1-j >= p).
#[inline(always)]
fn forecast_value(
    y: &[f64],
    order: ArimaOrder,
    params: &[f64],
    n: usize,
    z_back: impl Fn(usize) -> f64,
    e_back: impl Fn(usize) -> f64,
) -> f64 {
    let (p, q) = (order.p, order.q);
    let mut zf = params[0];
    for i in 0..p {
        if n > i {
            zf += params[1 + i] * z_back(i);
        }
    }
    for j in 0..q {
        if n > j && n - 1 - j >= p {
            zf += params[1 + p + j] * e_back(j);
        }
    }
    let mut yf = zf;
    let mut binom = 1.0;
    for k in 1..=order.d {
        binom = binom * (order.d + 1 - k) as f64 / k as f64;
        let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
        yf += sign * binom * y[y.len() - k];
    }
    yf
}

/// `arima_fit` kernel: validated CSS fit returning the parameters [c, phi.., theta..].
pub fn arima_fit(y: &[f64], order: ArimaOrder, init: Option<&[f64]>) -> Result<Vec<f64>> {
    validate(y, order)?;
    if let Some(v) = init {
        if v.len() != order.n_params() {
            return Err(Error::invalid(
                "init",
                format!("{} parameters", order.n_params()),
                format!("{}", v.len()),
            ));
        }
    }
    Ok(arima_fit_ws(y, order, init, &mut ArimaWorkspace::default()).0)
}

/// `arima_forecast` kernel: one step ahead, fitting first when `params` is `None`.
pub fn arima_forecast(y: &[f64], order: ArimaOrder, params: Option<&[f64]>) -> Result<f64> {
    validate(y, order)?;
    let mut ws = ArimaWorkspace::default();
    let fitted;
    let params = match params {
        Some(p) => {
            if p.len() != order.n_params() {
                return Err(Error::invalid(
                    "params",
                    format!("{} parameters", order.n_params()),
                    format!("{}", p.len()),
                ));
            }
            check_finite("params", p.iter())?;
            p
        }
        None => {
            fitted = arima_fit_ws(y, order, None, &mut ws).0;
            &fitted
        }
    };
    Ok(arima_forecast_ws(y, order, params, &mut ws))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn simulate_arma(n: usize, c: f64, phi: f64, theta: f64) -> Vec<f64> {
        let mut r = Rng::for_run(3, 0);
        let mut y = vec![0.0; n];
        let mut e_prev = 0.0;
        let mut y_prev = c / (1.0 - phi);
        for v in y.iter_mut() {
            let e = 0.5 * r.normal();
            *v = c + phi * y_prev + e + theta * e_prev;
            y_prev = *v;
            e_prev = e;
        }
        y
    }

    #[test]
    fn recovers_arma11_parameters() {
        let y = simulate_arma(4000, 0.2, 0.6, 0.3);
        let p = arima_fit(&y, ArimaOrder { p: 1, d: 0, q: 1 }, None).unwrap();
        assert!(
            (p[1] - 0.6).abs() < 0.05 && (p[2] - 0.3).abs() < 0.07,
            "{p:?}"
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let y = simulate_arma(60, 0.1, 0.5, -0.4);
        let order = ArimaOrder { p: 2, d: 1, q: 2 };
        let mut z = Vec::new();
        difference_into(&y, order.d, &mut z);
        let params = [0.05, 0.3, -0.1, 0.2, 0.1];
        let (mut e, mut jac) = (Vec::new(), Vec::new());
        residuals(&z, order, &params, &mut e, Some(&mut jac));
        let np = order.n_params();
        for k in 0..np {
            let h = 1e-7;
            let (mut pp, mut pm) = (params, params);
            pp[k] += h;
            pm[k] -= h;
            let (mut ep, mut em) = (Vec::new(), Vec::new());
            residuals(&z, order, &pp, &mut ep, None);
            residuals(&z, order, &pm, &mut em, None);
            for t in order.p..z.len() {
                let fd = (ep[t] - em[t]) / (2.0 * h);
                assert!((fd - jac[t * np + k]).abs() < 1e-6, "t={t} k={k}");
            }
        }
    }

    #[test]
    fn specialised_passes_are_bit_identical_to_the_generic_recursion() {
        let y = simulate_arma(57, 0.1, 0.5, -0.4);
        for p in 0..=MAX_FAST_ORDER {
            for q in 0..=MAX_FAST_ORDER {
                let order = ArimaOrder { p, d: 1, q };
                let np = order.n_params();
                let mut z = Vec::new();
                difference_into(&y, order.d, &mut z);
                let params: Vec<f64> = (0..np).map(|k| 0.3 - 0.17 * k as f64).collect();
                let (mut e, mut jac, mut jtj, mut grad) =
                    (Vec::new(), Vec::new(), Vec::new(), Vec::new());
                let sse =
                    residuals_normal(&z, order, &params, &mut e, &mut jac, &mut jtj, &mut grad);
                let (mut e2, mut jtj2, mut grad2) = (Vec::new(), vec![0.0; np * np], vec![0.0; np]);
                let sse2 = pass_fast::<true>(&z, order, &params, &mut e2, &mut jtj2, &mut grad2);
                assert_eq!(Some(sse), sse2, "{order:?}");
                assert_eq!((&e, &jtj, &grad), (&e2, &jtj2, &grad2), "{order:?}");
                let sse3 = pass_fast::<false>(&z, order, &params, &mut e2, &mut [], &mut []);
                assert_eq!((Some(sse), &e), (sse3, &e2), "{order:?}");
            }
        }
    }

    #[test]
    fn fit_stays_stationary_and_invertible_on_explosive_data() {
        let y: Vec<f64> = (0..50).map(|i| 1.1f64.powi(i)).collect();
        let order = ArimaOrder { p: 1, d: 0, q: 1 };
        let p = arima_fit(&y, order, None).unwrap();
        assert!(admissible(&p, order), "{p:?}");
        assert!(!admissible(&[0.0, 1.2, 0.0], order) && !admissible(&[0.0, 0.5, -1.5], order));
        let o2 = ArimaOrder { p: 2, d: 0, q: 0 };
        // 1 - 1.5 z + 0.56 z^2 has roots 1/0.7 and 1/0.8: stationary; 1.2 z makes it explosive.
        assert!(admissible(&[0.0, 1.5, -0.56], o2) && !admissible(&[0.0, 1.5, -0.4], o2));
    }

    #[test]
    fn differenced_forecast_of_a_line_is_exact() {
        let y: Vec<f64> = (0..20).map(|i| 2.0 + 0.5 * i as f64).collect();
        let f = arima_forecast(&y, ArimaOrder { p: 0, d: 1, q: 0 }, None).unwrap();
        assert!((f - 12.0).abs() < 1e-9);
        assert!(arima_fit(&y[..2], ArimaOrder { p: 1, d: 0, q: 1 }, None).is_err());
    }
}
