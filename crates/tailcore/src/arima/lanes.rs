//! Many ARIMA fits at once, one per SIMD lane (issue 10): the per-slot refits of V2/V3 are
//! M x D independent fits of series of the same length, and one fit's residual pass is a chain
//! of dependent scalar flops. Running L fits side by side, lane l doing exactly what
//! `arima_fit_forecast_ws` does for its series (the same operations in the same order, every
//! branch of the Levenberg-Marquardt loop taken per lane through a mask), turns L scalar flops
//! into one vector flop and gives bit-identical results: IEEE-754 add, sub, mul, div and sqrt
//! are exact per lane, and Rust never contracts a * b + c into an FMA.
//!
//! A step of the lane loop is one try of every lane still fitting; lanes that finished (or, for
//! a padded chunk, never started) ride along and their results are dropped. The cost is the
//! longest fit of the chunk, not the mean.

// Index loops over lanes and parameters, written like the scalar recursion they must match.
#![allow(clippy::needless_range_loop)]

use super::{
    admissible, difference_into, forecast_value, pass_fast_order, ArimaOrder, ArimaWorkspace,
    FAST_NP, MAX_FAST_ORDER, MAX_ITER, MAX_ITER_WARM, MAX_TRIES, REL_TOL,
};

/// Reusable buffers of `arima_fit_forecast_batch`.
#[derive(Debug, Clone, Default)]
pub struct BatchWorkspace {
    /// The differenced series of one chunk, interleaved: z[t * L + lane].
    zl: Vec<f64>,
    z: Vec<f64>,
    scalar: ArimaWorkspace,
}

/// One lane-wide value.
type V<const L: usize> = [f64; L];

/// The state of the lanes' fits that a residual pass produces.
#[derive(Clone, Copy)]
struct PassOut<const L: usize> {
    sse: V<L>,
    /// Upper triangle of J^T J, jtj[k][l] for l >= k.
    jtj: [[V<L>; FAST_NP]; FAST_NP],
    /// -J^T e.
    grad: [V<L>; FAST_NP],
    /// e[n-1-j] for j < Q: what the forecast needs of the residuals.
    etail: [V<L>; MAX_FAST_ORDER],
}

/// `pass_pq::<P, Q, JAC>` for L interleaved series at once, lane by lane the same operations.
/// Without `JAC` the normal equations are left at zero.
#[inline(always)]
fn pass_lanes<const P: usize, const Q: usize, const L: usize, const JAC: bool>(
    zl: &[f64],
    n: usize,
    params: &[V<L>; FAST_NP],
) -> PassOut<L> {
    let np = 1 + P + Q;
    let z = |t: usize| -> V<L> {
        let mut v = [0.0; L];
        v.copy_from_slice(&zl[t * L..(t + 1) * L]);
        v
    };
    let c = params[0];
    // eprev[j] = e[t-1-j]; rows[j] = the Jacobian row of t-1-j.
    let mut eprev = [[0.0; L]; MAX_FAST_ORDER];
    let mut rows = [[[0.0; L]; FAST_NP]; MAX_FAST_ORDER];
    let mut acc = [[[0.0; L]; FAST_NP]; FAST_NP];
    let mut g = [[0.0; L]; FAST_NP];
    let mut sse = [0.0; L];
    for t in P..n {
        let jmax = Q.min(t - P);
        let zt = z(t);
        let mut et = [0.0; L];
        for l in 0..L {
            et[l] = zt[l] - c[l];
        }
        for i in 0..P {
            let zi = z(t - 1 - i);
            for l in 0..L {
                et[l] -= params[1 + i][l] * zi[l];
            }
        }
        for j in 0..jmax {
            for l in 0..L {
                et[l] -= params[1 + P + j][l] * eprev[j][l];
            }
        }
        for l in 0..L {
            sse[l] += et[l] * et[l];
        }
        // The Jacobian row of t (it reads e[t-1-j] before the ring below moves) and its sums.
        if JAC {
            let mut row = [[0.0; L]; FAST_NP];
            for (k, rk) in row.iter_mut().enumerate().take(np) {
                // direct_partial: -1 for c, -z_{t-k} for phi_k, -e_{t-1-j} for theta_j (j < t-P).
                let mut dk = if k == 0 {
                    [-1.0; L]
                } else if k <= P {
                    let zk = z(t - k);
                    let mut v = [0.0; L];
                    for l in 0..L {
                        v[l] = -zk[l];
                    }
                    v
                } else if k - 1 - P < t - P {
                    let mut v = [0.0; L];
                    for l in 0..L {
                        v[l] = -eprev[k - 1 - P][l];
                    }
                    v
                } else {
                    [0.0; L]
                };
                for jj in 0..jmax {
                    for l in 0..L {
                        dk[l] -= params[1 + P + jj][l] * rows[jj][k][l];
                    }
                }
                *rk = dk;
            }
            for k in 0..np {
                for l in 0..L {
                    g[k][l] += row[k][l] * et[l];
                }
                for m in k..np {
                    for l in 0..L {
                        acc[k][m][l] += row[k][l] * row[m][l];
                    }
                }
            }
            if Q > 0 {
                for j in (1..Q).rev() {
                    rows[j] = rows[j - 1];
                }
                rows[0] = row;
            }
        }
        if Q > 0 {
            for j in (1..Q).rev() {
                eprev[j] = eprev[j - 1];
            }
            eprev[0] = et;
        }
    }
    let mut grad = [[0.0; L]; FAST_NP];
    for k in 0..np {
        for l in 0..L {
            grad[k][l] = -g[k][l];
        }
    }
    PassOut {
        sse,
        jtj: acc,
        grad,
        etail: eprev,
    }
}

/// `cholesky_solve` of (J^T J + lambda (diag(J^T J) + 1e-12)) delta = grad per lane; the mask says
/// where the matrix was positive definite. Only the upper triangle of `jtj` is read (the scalar
/// path's lower triangle is its mirror).
#[inline(always)]
fn lm_solve<const NP: usize, const L: usize>(
    jtj: &[[V<L>; FAST_NP]; FAST_NP],
    grad: &[V<L>; FAST_NP],
    lambda: &V<L>,
) -> ([V<L>; NP], [bool; L]) {
    // a[i][j] for j <= i: the factor, built in place of the lower triangle as the scalar does.
    let mut a = [[[0.0; L]; NP]; NP];
    for i in 0..NP {
        for j in 0..=i {
            a[i][j] = jtj[j][i];
        }
        for l in 0..L {
            a[i][i][l] += lambda[l] * (jtj[i][i][l] + 1e-12);
        }
    }
    let mut ok = [true; L];
    for j in 0..NP {
        let mut s = a[j][j];
        for k in 0..j {
            for l in 0..L {
                s[l] -= a[j][k][l] * a[j][k][l];
            }
        }
        let mut ljj = [0.0; L];
        for l in 0..L {
            ok[l] &= !(s[l].is_nan() || s[l] <= 0.0 || !s[l].is_finite());
            ljj[l] = s[l].sqrt();
        }
        a[j][j] = ljj;
        for i in j + 1..NP {
            let mut s = a[i][j];
            for k in 0..j {
                for l in 0..L {
                    s[l] -= a[i][k][l] * a[j][k][l];
                }
            }
            for l in 0..L {
                a[i][j][l] = s[l] / ljj[l];
            }
        }
    }
    let mut x = [[0.0; L]; NP];
    for i in 0..NP {
        let mut s = grad[i];
        for k in 0..i {
            for l in 0..L {
                s[l] -= a[i][k][l] * x[k][l];
            }
        }
        for l in 0..L {
            x[i][l] = s[l] / a[i][i][l];
        }
    }
    for i in (0..NP).rev() {
        let mut s = x[i];
        for k in i + 1..NP {
            for l in 0..L {
                s[l] -= a[k][i][l] * x[k][l];
            }
        }
        for l in 0..L {
            x[i][l] = s[l] / a[i][i][l];
        }
    }
    (x, ok)
}

/// The inputs of one chunk of L fits.
struct Chunk<'a, const L: usize> {
    /// The original series, n points each (for the forecast's undifferencing).
    ys: [&'a [f64]; L],
    /// Warm starts (None: c = mean(z), phi = theta = 0).
    inits: [Option<&'a [f64]>; L],
    /// Lanes that carry a real fit (the others pad the chunk).
    live: [bool; L],
}

/// Fits and forecasts the L series of `chunk`; lane l's (params, sigma2, forecast) equal
/// `arima_fit_forecast_ws` on its series bit for bit.
#[inline(always)]
fn fit_chunk<const P: usize, const Q: usize, const NP: usize, const L: usize>(
    chunk: &Chunk<'_, L>,
    order: ArimaOrder,
    ws: &mut BatchWorkspace,
    out: &mut [Fitted],
) {
    debug_assert_eq!(NP, 1 + P + Q);
    let np = NP;
    let mut nz = 0;
    let mut params = [[0.0; L]; FAST_NP];
    // The scalar fit's iteration cap per lane: fewer for a warm start.
    let mut max_iter = [MAX_ITER; L];
    for l in 0..L {
        difference_into(chunk.ys[l], order.d, &mut ws.z);
        if l == 0 {
            nz = ws.z.len();
            ws.zl.clear();
            ws.zl.resize(nz * L, 0.0);
        }
        for (t, v) in ws.z.iter().enumerate() {
            ws.zl[t * L + l] = *v;
        }
        let warm = matches!(chunk.inits[l], Some(v) if v.len() == np && admissible(v, order));
        if warm {
            max_iter[l] = MAX_ITER_WARM;
        }
        match chunk.inits[l] {
            Some(v) if warm => {
                for k in 0..np {
                    params[k][l] = v[k];
                }
            }
            // The same expression as the scalar fit's cold start (Sum's starting value included).
            _ => params[0][l] = ws.z.iter().sum::<f64>() / ws.z.len() as f64,
        }
    }
    let mut cur = pass_lanes::<P, Q, L, true>(&ws.zl, nz, &params);
    let mut lambda = [1e-3; L];
    let mut iters = [0usize; L];
    let mut tries = [0usize; L];
    let mut active = [false; L];
    for l in 0..L {
        active[l] = chunk.live[l] && cur.sse[l].is_finite();
    }
    loop {
        // Every fitting lane tries (lambda x 10 after each failure) until its trial needs a
        // residual pass: most tries end at a failed factorization or an inadmissible step, which
        // cost no pass, so the vector passes are only the ones some lane needs.
        let mut trial = params;
        let mut pending = [false; L];
        loop {
            let mut need = [false; L];
            for l in 0..L {
                need[l] = active[l] && !pending[l];
            }
            if !need.iter().any(|&b| b) {
                break;
            }
            // This try and, speculatively, the next one (lambda x 10, the value a rejection
            // gives): the two solves are independent, so their division chains overlap.
            let mut lambda_next = lambda;
            for v in lambda_next.iter_mut() {
                *v *= 10.0;
            }
            let solves = [
                lm_solve::<NP, L>(&cur.jtj, &cur.grad, &lambda),
                lm_solve::<NP, L>(&cur.jtj, &cur.grad, &lambda_next),
            ];
            for l in 0..L {
                for (delta, ok) in &solves {
                    if !need[l] || !active[l] {
                        break;
                    }
                    let mut pl = [0.0; FAST_NP];
                    for k in 0..np {
                        pl[k] = params[k][l] + delta[k][l];
                    }
                    if ok[l] && admissible(&pl[..np], order) {
                        pending[l] = true;
                        for k in 0..np {
                            trial[k][l] = pl[k];
                        }
                        break;
                    }
                    reject(&mut lambda[l], &mut tries[l], &mut active[l]);
                }
            }
        }
        if !pending.iter().any(|&b| b) {
            break;
        }
        // A trial in its lane's last iteration ends that fit whatever it gives (as in the scalar
        // fit): when every pending lane is there, nobody reads the normal equations.
        let needs_jac = (0..L).any(|l| pending[l] && iters[l] + 1 < max_iter[l]);
        let new = if needs_jac {
            pass_lanes::<P, Q, L, true>(&ws.zl, nz, &trial)
        } else {
            pass_lanes::<P, Q, L, false>(&ws.zl, nz, &trial)
        };
        for l in 0..L {
            if !pending[l] {
                continue;
            }
            let s_new = new.sse[l];
            if s_new.is_finite() && s_new < cur.sse[l] {
                lambda[l] = (lambda[l] / 10.0).max(1e-12);
                let improvement = cur.sse[l] - s_new;
                for k in 0..np {
                    params[k][l] = trial[k][l];
                }
                copy_lane(&mut cur, &new, l);
                iters[l] += 1;
                tries[l] = 0;
                if improvement <= REL_TOL * s_new.max(1e-300) || iters[l] == max_iter[l] {
                    active[l] = false;
                }
            } else {
                reject(&mut lambda[l], &mut tries[l], &mut active[l]);
            }
        }
    }
    let dof = (nz - order.p).max(1) as f64;
    for l in 0..L {
        if !chunk.live[l] {
            continue;
        }
        let mut pl = [0.0; FAST_NP];
        for k in 0..np {
            pl[k] = params[k][l];
        }
        let mut ztail = [0.0; MAX_FAST_ORDER];
        for (i, zt) in ztail.iter_mut().enumerate().take(order.p) {
            if nz > i {
                *zt = ws.zl[(nz - 1 - i) * L + l];
            }
        }
        let mut etail = [0.0; MAX_FAST_ORDER];
        for (j, et) in etail.iter_mut().enumerate().take(order.q) {
            *et = cur.etail[j][l];
        }
        let forecast = forecast_value(
            chunk.ys[l],
            order,
            &pl[..np],
            nz,
            |i| ztail[i],
            |j| etail[j],
        );
        out[l] = Fitted {
            params: pl,
            sigma2: cur.sse[l] / dof,
            forecast,
        };
    }
}

/// A failed try: the scalar fit's `lambda *= 10`, and the end of the fit after MAX_TRIES.
#[inline(always)]
fn reject(lambda: &mut f64, tries: &mut usize, active: &mut bool) {
    *lambda *= 10.0;
    *tries += 1;
    if *tries == MAX_TRIES {
        *active = false;
    }
}

/// Copies lane l of a pass's output.
#[inline(always)]
fn copy_lane<const L: usize>(dst: &mut PassOut<L>, src: &PassOut<L>, l: usize) {
    dst.sse[l] = src.sse[l];
    for k in 0..FAST_NP {
        dst.grad[k][l] = src.grad[k][l];
        for m in 0..FAST_NP {
            dst.jtj[k][m][l] = src.jtj[k][m][l];
        }
    }
    for j in 0..MAX_FAST_ORDER {
        dst.etail[j][l] = src.etail[j][l];
    }
}

/// One fit of a batch: parameters [c, phi.., theta..] (the first 1 + p + q entries), the
/// residual variance SSE / (n - p) and the one-step forecast of y.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Fitted {
    pub params: [f64; FAST_NP],
    pub sigma2: f64,
    pub forecast: f64,
}

/// Fits (warm-started from `inits[i]`) and forecasts each of `ys` one step: item i equals
/// `arima_fit_forecast_ws(ys[i], order, inits[i], ..)` bit for bit. Orders with p, q <= 2 run
/// several fits per SIMD lane set ([`Lanes::best`]), chunking series of equal length;
/// others run one by one. `out` is resized to `ys.len()`.
pub fn arima_fit_forecast_batch(
    ys: &[&[f64]],
    order: ArimaOrder,
    inits: &[Option<&[f64]>],
    ws: &mut BatchWorkspace,
    out: &mut Vec<Fitted>,
) {
    arima_fit_forecast_batch_with(Lanes::best(), ys, order, inits, ws, out)
}

/// The lane sets of `arima_fit_forecast_batch_with`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lanes {
    /// 4 lanes in portable code (what the compiler's baseline target makes of it).
    Portable4,
    /// 4 lanes in AVX2 registers.
    Avx2x4,
    /// 8 lanes in AVX-512 registers.
    Avx512x8,
}

impl Lanes {
    /// Whether this CPU can run `self`.
    pub fn available(self) -> bool {
        match self {
            Lanes::Portable4 => true,
            #[cfg(target_arch = "x86_64")]
            Lanes::Avx2x4 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Lanes::Avx512x8 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The lane set the simulator uses: AVX2 where the CPU has it, then AVX-512, then portable.
    /// AVX2 before AVX-512 because it measured faster at every batch size of the paper's grid
    /// (6 to 42 fits: 25.4 against 27.3 us for 42, 7.0 against 8.9 for 12): the pass is
    /// throughput-bound, cores that issue one 512-bit or two 256-bit FP operations per cycle gain
    /// nothing from 8 lanes, and 4-lane chunks lose less to padding and to lanes that wait for
    /// their chunk's slowest fit. Every lane set gives the same bits, so this is speed only.
    ///
    /// A path forced by `TAILWNCS_SIMD` (`simd`) is taken instead: `avx512` runs the 8 lanes.
    pub fn best() -> Lanes {
        use crate::simd::{Choice, Level};
        match crate::simd::choice() {
            Choice::Force(Level::Portable) => Lanes::Portable4,
            Choice::Force(Level::Avx2) => Lanes::Avx2x4,
            Choice::Force(Level::Avx512) => Lanes::Avx512x8,
            Choice::Auto => [Lanes::Avx2x4, Lanes::Avx512x8]
                .into_iter()
                .find(|l| l.available())
                .unwrap_or(Lanes::Portable4),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Lanes::Portable4 => "portable x4",
            Lanes::Avx2x4 => "avx2 x4",
            Lanes::Avx512x8 => "avx512 x8",
        }
    }
}

/// `arima_fit_forecast_batch` on a chosen lane set (`Portable4` where `lanes` is not available),
/// for benchmarks and tests: every choice gives the same bits.
pub fn arima_fit_forecast_batch_with(
    lanes: Lanes,
    ys: &[&[f64]],
    order: ArimaOrder,
    inits: &[Option<&[f64]>],
    ws: &mut BatchWorkspace,
    out: &mut Vec<Fitted>,
) {
    assert_eq!(ys.len(), inits.len(), "one warm start (or None) per series");
    out.clear();
    out.resize(ys.len(), Fitted::default());
    if !pass_fast_order(order) {
        scalar_items(ys, order, inits, ws, out, 0..ys.len());
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if lanes.available() {
        match lanes {
            // SAFETY: the CPU has the features (`available`).
            Lanes::Avx512x8 => return unsafe { batch_avx512(ys, order, inits, ws, out) },
            Lanes::Avx2x4 => return unsafe { batch_avx2(ys, order, inits, ws, out) },
            Lanes::Portable4 => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = lanes; // only the portable lanes exist there
    batch_lanes::<4>(ys, order, inits, ws, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn batch_avx512(
    ys: &[&[f64]],
    order: ArimaOrder,
    inits: &[Option<&[f64]>],
    ws: &mut BatchWorkspace,
    out: &mut [Fitted],
) {
    batch_lanes::<8>(ys, order, inits, ws, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn batch_avx2(
    ys: &[&[f64]],
    order: ArimaOrder,
    inits: &[Option<&[f64]>],
    ws: &mut BatchWorkspace,
    out: &mut [Fitted],
) {
    batch_lanes::<4>(ys, order, inits, ws, out);
}

fn scalar_items(
    ys: &[&[f64]],
    order: ArimaOrder,
    inits: &[Option<&[f64]>],
    ws: &mut BatchWorkspace,
    out: &mut [Fitted],
    items: std::ops::Range<usize>,
) {
    for i in items {
        let (params, sigma2, forecast) =
            super::arima_fit_forecast_ws(ys[i], order, inits[i], &mut ws.scalar);
        let mut p = [0.0; FAST_NP];
        p[..params.len()].copy_from_slice(&params);
        out[i] = Fitted {
            params: p,
            sigma2,
            forecast,
        };
    }
}

/// Chunks of L series of equal length through `fit_chunk`; the last chunk is padded with copies
/// of its first series, whose results are dropped.
#[inline(always)]
pub(super) fn batch_lanes<const L: usize>(
    ys: &[&[f64]],
    order: ArimaOrder,
    inits: &[Option<&[f64]>],
    ws: &mut BatchWorkspace,
    out: &mut [Fitted],
) {
    let mut start = 0;
    while start < ys.len() {
        let end = (start + L).min(ys.len());
        let n = ys[start].len();
        if ys[start..end].iter().any(|y| y.len() != n) {
            scalar_items(ys, order, inits, ws, out, start..end);
            start = end;
            continue;
        }
        let mut chunk = Chunk {
            ys: [ys[start]; L],
            inits: [inits[start]; L],
            live: [false; L],
        };
        for (l, i) in (start..end).enumerate() {
            chunk.ys[l] = ys[i];
            chunk.inits[l] = inits[i];
            chunk.live[l] = true;
        }
        macro_rules! go {
            ($p:literal, $q:literal) => {
                fit_chunk::<$p, $q, { 1 + $p + $q }, L>(&chunk, order, ws, &mut out[start..end])
            };
        }
        match_fast_order!(
            order,
            go,
            scalar_items(ys, order, inits, ws, out, start..end)
        );
        start = end;
    }
}

#[cfg(test)]
mod tests {
    use super::super::arima_fit_forecast_ws;
    use super::*;
    use crate::rng::Rng;

    fn bits(f: &Fitted) -> Vec<u64> {
        let mut v: Vec<u64> = f.params.iter().map(|x| x.to_bits()).collect();
        v.push(f.sigma2.to_bits());
        v.push(f.forecast.to_bits());
        v
    }

    /// Series of every kind the simulator feeds the fits: ARMA-like noise, a drifting random
    /// walk, a constant (singular normal equations), an explosive one, one whose squares
    /// overflow, and small windows at the minimum length.
    fn series(r: &mut Rng, kind: usize, n: usize) -> Vec<f64> {
        let mut y = vec![0.0; n];
        let (mut prev, mut e_prev) = (0.0, 0.0);
        for (t, v) in y.iter_mut().enumerate() {
            let e = r.normal();
            *v = match kind {
                0 => 0.2 + 0.7 * prev + e + 0.3 * e_prev,
                1 => prev + 0.1 + 0.05 * e,
                2 => 1.5,
                3 => 1.1f64.powi(t as i32),
                4 => 1e160 * (1.0 + e),
                _ => -0.9 * prev + e,
            };
            prev = *v;
            e_prev = e;
        }
        y
    }

    #[test]
    fn batch_fits_are_bit_identical_to_one_by_one_fits() {
        let mut r = Rng::for_run(11, 0);
        let mut ws = BatchWorkspace::default();
        let mut scalar = ArimaWorkspace::default();
        let mut out = Vec::new();
        for p in 0..=MAX_FAST_ORDER {
            for q in 0..=MAX_FAST_ORDER {
                for d in 0..=1 {
                    let order = ArimaOrder { p, d, q };
                    let np = order.n_params();
                    for n in [order.min_points(), order.min_points() + 1, 50] {
                        // 13 series: several chunks of 4 and of 8, the last one padded.
                        let ys: Vec<Vec<f64>> = (0..13).map(|i| series(&mut r, i % 6, n)).collect();
                        // Warm starts: a previous fit, none, an inadmissible one, a wrong length.
                        let prev: Vec<Vec<f64>> = ys
                            .iter()
                            .map(|y| arima_fit_forecast_ws(&y[1..], order, None, &mut scalar).0)
                            .collect();
                        let bad = vec![0.0, 1.5, 2.0, 0.1, 0.1][..np].to_vec();
                        let short = vec![0.0; np - 1];
                        let inits: Vec<Option<&[f64]>> = (0..13)
                            .map(|i| match i % 4 {
                                0 | 1 => Some(prev[i].as_slice()),
                                2 => None,
                                _ if i % 8 == 3 => Some(bad.as_slice()),
                                _ => Some(short.as_slice()),
                            })
                            .collect();
                        let yr: Vec<&[f64]> = ys.iter().map(|y| y.as_slice()).collect();
                        let want: Vec<Vec<u64>> = (0..13)
                            .map(|i| {
                                let (pa, s2, f) =
                                    arima_fit_forecast_ws(yr[i], order, inits[i], &mut scalar);
                                let mut fp = [0.0; FAST_NP];
                                fp[..np].copy_from_slice(&pa);
                                bits(&Fitted {
                                    params: fp,
                                    sigma2: s2,
                                    forecast: f,
                                })
                            })
                            .collect();
                        arima_fit_forecast_batch(&yr, order, &inits, &mut ws, &mut out);
                        let got: Vec<Vec<u64>> = out.iter().map(bits).collect();
                        assert_eq!(got, want, "dispatched, {order:?} n={n}");
                        let mut o4 = vec![Fitted::default(); 13];
                        batch_lanes::<4>(&yr, order, &inits, &mut ws, &mut o4);
                        assert_eq!(o4.iter().map(bits).collect::<Vec<_>>(), want, "L=4");
                        let mut o8 = vec![Fitted::default(); 13];
                        batch_lanes::<8>(&yr, order, &inits, &mut ws, &mut o8);
                        assert_eq!(o8.iter().map(bits).collect::<Vec<_>>(), want, "L=8");
                    }
                }
            }
        }
    }

    #[test]
    fn unequal_lengths_and_slow_orders_fall_back_to_one_by_one_fits() {
        let mut r = Rng::for_run(12, 0);
        let mut scalar = ArimaWorkspace::default();
        let mut ws = BatchWorkspace::default();
        let mut out = Vec::new();
        for order in [
            ArimaOrder { p: 1, d: 0, q: 1 },
            ArimaOrder { p: 3, d: 1, q: 1 },
        ] {
            let ys: Vec<Vec<f64>> = (0..6).map(|i| series(&mut r, 0, 20 + i)).collect();
            let yr: Vec<&[f64]> = ys.iter().map(|y| y.as_slice()).collect();
            let inits = vec![None; 6];
            arima_fit_forecast_batch(&yr, order, &inits, &mut ws, &mut out);
            for (i, y) in yr.iter().enumerate() {
                let (pa, s2, f) = arima_fit_forecast_ws(y, order, None, &mut scalar);
                assert_eq!(out[i].sigma2.to_bits(), s2.to_bits(), "{order:?} {i}");
                assert_eq!(out[i].forecast.to_bits(), f.to_bits(), "{order:?} {i}");
                if pa.len() <= FAST_NP {
                    assert_eq!(&out[i].params[..pa.len()], &pa[..]);
                }
            }
        }
    }
}
