//! Bindings of the standalone kernels: channel estimation and power, GP regression, Riccati and
//! Lyapunov solvers, Upsilon/Gamma and value of information, ARIMA, and the schedulers' steps.

use crate::{fail_if, guarded, no_panic, shape_err, to_pyerr, view_ix, view_nd, IntoPy};
use nalgebra::{Const, DMatrix, DVector, Dim, OMatrix, SMatrix, SVector};
use numpy::ndarray::{Array1, Array2, Array3, ArrayView2, ArrayView3, ArrayViewD, Ix1, Ix2, Ix3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use tailcore::{arima, channel, gpr, lyapunov, scheduler, Error};

/// Largest matrix a kernel returns, in entries (8 GiB of f64).
const MAX_MATRIX_ENTRIES: u128 = 1 << 30;

/// Adds the batch index an error occurred at to its parameter name.
fn at(i: usize, e: Error) -> Error {
    e.map_param(|p| {
        if p.is_empty() {
            format!("batch item {i}: ")
        } else {
            format!("{p}[{i}]")
        }
    })
}

fn dmat(v: &ArrayViewD<'_, f64>) -> DMatrix<f64> {
    let s = v.shape();
    DMatrix::from_fn(s[0], s[1], |i, j| v[[i, j]])
}

fn to_nd2(m: &DMatrix<f64>) -> Array2<f64> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)])
}

fn square(name: &str, m: &DMatrix<f64>, n: usize) -> Result<(), Error> {
    if m.nrows() != n || m.ncols() != n {
        return Err(Error::invalid(
            name,
            format!("shape ({n}, {n})"),
            format!("shape {:?}", m.shape()),
        ));
    }
    Ok(())
}

type Pair2<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);
type MeanVar<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);

#[pyfunction]
fn mmse<'py>(
    py: Python<'py>,
    f: PyReadonlyArrayDyn<'py, f64>,
    s: PyReadonlyArrayDyn<'py, f64>,
    p: f64,
    n0: f64,
) -> PyResult<Pair2<'py>> {
    no_panic(py, || {
        let fm = dmat(&view_nd("F", &f, 2).py_err(py)?);
        let sm = dmat(&view_nd("S", &s, 2).py_err(py)?);
        square("S", &sm, fm.ncols()).py_err(py)?;
        let (g, v) = guarded(py, || channel::mmse(&fm, &sm, p, n0))?.py_err(py)?;
        Ok((to_nd2(&g).into_pyarray(py), to_nd2(&v).into_pyarray(py)))
    })
}

fn mmse_fixed<const R: usize, const D: usize>(
    f: &ArrayView3<'_, f64>,
    s: &ArrayView3<'_, f64>,
    p: &[f64],
    n0: f64,
    g_out: &mut Array3<f64>,
    v_out: &mut Array3<f64>,
) -> Result<(), Error> {
    for b in 0..p.len() {
        let fm = SMatrix::<f64, R, D>::from_fn(|i, j| f[[b, i, j]]);
        let sm = SMatrix::<f64, D, D>::from_fn(|i, j| s[[b, i, j]]);
        let (g, v) = channel::mmse(&fm, &sm, p[b], n0).map_err(|e| at(b, e))?;
        write3(g_out, b, &g);
        write3(v_out, b, &v);
    }
    Ok(())
}

fn write3<R: Dim, C: Dim, S: nalgebra::RawStorage<f64, R, C>>(
    out: &mut Array3<f64>,
    b: usize,
    m: &nalgebra::Matrix<f64, R, C, S>,
) {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out[[b, i, j]] = m[(i, j)];
        }
    }
}

type Pair3<'py> = (Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>);

#[pyfunction]
fn mmse_batch<'py>(
    py: Python<'py>,
    f: PyReadonlyArrayDyn<'py, f64>,
    s: PyReadonlyArrayDyn<'py, f64>,
    p: PyReadonlyArrayDyn<'py, f64>,
    n0: f64,
) -> PyResult<Pair3<'py>> {
    no_panic(py, || {
        let fv = view_ix::<Ix3>("F", &f, 3).py_err(py)?;
        let sv = view_ix::<Ix3>("S", &s, 3).py_err(py)?;
        let pv = view_ix::<Ix1>("p", &p, 1).py_err(py)?;
        let (nb, r, d) = (fv.shape()[0], fv.shape()[1], fv.shape()[2]);
        fail_if(sv.shape() != [nb, d, d], || {
            shape_err("S", &format!("shape ({nb}, {d}, {d})"), sv.shape())
        })
        .py_err(py)?;
        fail_if(pv.len() != nb, || {
            shape_err("p", &format!("shape ({nb},)"), pv.shape())
        })
        .py_err(py)?;
        let pvec: Vec<f64> = pv.iter().copied().collect();
        let (g, v) = guarded(py, || -> Result<(Array3<f64>, Array3<f64>), Error> {
            let mut g = Array3::zeros((nb, d, r));
            let mut v = Array3::zeros((nb, d, d));
            match (r, d) {
                (4, 2) => mmse_fixed::<4, 2>(&fv, &sv, &pvec, n0, &mut g, &mut v)?,
                (2, 2) => mmse_fixed::<2, 2>(&fv, &sv, &pvec, n0, &mut g, &mut v)?,
                (2, 1) => mmse_fixed::<2, 1>(&fv, &sv, &pvec, n0, &mut g, &mut v)?,
                (1, 1) => mmse_fixed::<1, 1>(&fv, &sv, &pvec, n0, &mut g, &mut v)?,
                _ => {
                    for b in 0..nb {
                        let fm = DMatrix::from_fn(r, d, |i, j| fv[[b, i, j]]);
                        let sm = DMatrix::from_fn(d, d, |i, j| sv[[b, i, j]]);
                        let (gb, vb) =
                            channel::mmse(&fm, &sm, pvec[b], n0).map_err(|e| at(b, e))?;
                        write3(&mut g, b, &gb);
                        write3(&mut v, b, &vb);
                    }
                }
            }
            Ok((g, v))
        })?
        .py_err(py)?;
        Ok((g.into_pyarray(py), v.into_pyarray(py)))
    })
}

#[pyfunction]
fn periodic_kernel<'py>(
    py: Python<'py>,
    t1: PyReadonlyArrayDyn<'py, f64>,
    t2: PyReadonlyArrayDyn<'py, f64>,
    h: f64,
    l: f64,
    s: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    no_panic(py, || {
        let a = view_nd("t1", &t1, 1).py_err(py)?;
        let b = view_nd("t2", &t2, 1).py_err(py)?;
        gpr::GprHyper {
            h,
            l,
            s,
            noise: 0.0,
        }
        .validate()
        .py_err(py)?;
        tailcore::error::check_finite("t1", a.iter()).py_err(py)?;
        tailcore::error::check_finite("t2", b.iter()).py_err(py)?;
        let entries = a.len() as u128 * b.len() as u128;
        if entries > MAX_MATRIX_ENTRIES {
            return Err(to_pyerr(
                py,
                Error::resource(
                    "t1, t2",
                    format!("a {} x {} matrix ({entries} entries)", a.len(), b.len()),
                    format!("{MAX_MATRIX_ENTRIES} entries"),
                ),
            ));
        }
        let out = Array2::from_shape_fn((a.len(), b.len()), |(i, j)| {
            gpr::periodic_kernel(a[[i]], b[[j]], h, l, s)
        });
        Ok(out.into_pyarray(py))
    })
}

#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn gpr_predict<'py>(
    py: Python<'py>,
    t_obs: PyReadonlyArrayDyn<'py, f64>,
    y_obs: PyReadonlyArrayDyn<'py, f64>,
    t_query: f64,
    h: f64,
    l: f64,
    s: f64,
    noise: f64,
) -> PyResult<(Bound<'py, PyArray1<f64>>, f64)> {
    no_panic(py, || {
        let t: Vec<f64> = view_nd("t_obs", &t_obs, 1)
            .py_err(py)?
            .iter()
            .copied()
            .collect();
        let yv = view_nd("y_obs", &y_obs, 2).py_err(py)?;
        let (n, d) = (yv.shape()[0], yv.shape()[1]);
        fail_if(n != t.len(), || {
            shape_err(
                "y_obs",
                &format!("{} rows, one per entry of t_obs", t.len()),
                yv.shape(),
            )
        })
        .py_err(py)?;
        let y: Vec<f64> = (0..n)
            .flat_map(|i| (0..d).map(move |j| (i, j)))
            .map(|(i, j)| yv[[i, j]])
            .collect();
        let hp = gpr::GprHyper { h, l, s, noise };
        let (mean, var) = guarded(py, || gpr::gpr_predict(&t, &y, d, t_query, hp))?.py_err(py)?;
        Ok((Array1::from(mean).into_pyarray(py), var))
    })
}

#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn gpr_predict_batch<'py>(
    py: Python<'py>,
    t_obs: PyReadonlyArrayDyn<'py, f64>,
    y_obs: PyReadonlyArrayDyn<'py, f64>,
    t_query: PyReadonlyArrayDyn<'py, f64>,
    h: f64,
    l: f64,
    s: f64,
    noise: f64,
) -> PyResult<MeanVar<'py>> {
    no_panic(py, || {
        let tv = view_ix::<Ix2>("t_obs", &t_obs, 2).py_err(py)?;
        let yv = view_ix::<Ix3>("y_obs", &y_obs, 3).py_err(py)?;
        let qv = view_ix::<Ix1>("t_query", &t_query, 1).py_err(py)?;
        let (nb, n) = (tv.shape()[0], tv.shape()[1]);
        let d = yv.shape()[2];
        fail_if(yv.shape()[..2] != [nb, n], || {
            shape_err("y_obs", &format!("shape ({nb}, {n}, D)"), yv.shape())
        })
        .py_err(py)?;
        fail_if(qv.len() != nb, || {
            shape_err("t_query", &format!("shape ({nb},)"), qv.shape())
        })
        .py_err(py)?;
        let hp = gpr::GprHyper { h, l, s, noise };
        hp.validate().py_err(py)?;
        if n == 0 {
            return Err(to_pyerr(
                py,
                Error::invalid("t_obs", "at least one observation", "0"),
            ));
        }
        if d == 0 {
            return Err(to_pyerr(
                py,
                Error::invalid("y_obs", "shape (B, n, D) with D >= 1", "D = 0"),
            ));
        }
        let (mean, var) = guarded(py, || -> Result<(Array2<f64>, Array1<f64>), Error> {
            tailcore::error::check_finite("t_obs", tv.iter())?;
            tailcore::error::check_finite("y_obs", yv.iter())?;
            tailcore::error::check_finite("t_query", qv.iter())?;
            use rayon::prelude::*;
            // Contiguous copies (a no-op for C-ordered input): slice indexing in the item loop
            // instead of strided ndarray indexing, which cost as much as the kernel itself.
            let tc = tv.as_standard_layout();
            let yc = yv.as_standard_layout();
            let (t_all, y_all) = (
                tc.as_slice().expect("standard layout"),
                yc.as_slice().expect("standard layout"),
            );
            let mut mean = vec![0.0; nb * d];
            let mut var = vec![0.0; nb];
            // Items are independent: spread them over the threads. Each item's numbers do not
            // depend on the thread count, and the error reported is the lowest-index one.
            let errors: Vec<Option<Error>> = mean
                .par_chunks_mut(d.max(1))
                .zip(var.par_iter_mut())
                .enumerate()
                .map(|(b, (m, vb))| {
                    let t = &t_all[b * n..(b + 1) * n];
                    let yb = &y_all[b * n * d..(b + 1) * n * d];
                    let y = |i: usize, j: usize| yb[i * d + j];
                    let res = if n <= gpr::FIXED_WINDOW && d == 2 {
                        gpr::GprFactor::new(Const::<{ gpr::FIXED_WINDOW }>, Const::<2>, t, y, hp)
                            .map(|f| f.predict_into(qv[[b]], m))
                    } else if n <= gpr::FIXED_WINDOW {
                        gpr::GprFactor::new(
                            Const::<{ gpr::FIXED_WINDOW }>,
                            nalgebra::Dyn(d),
                            t,
                            y,
                            hp,
                        )
                        .map(|f| f.predict_into(qv[[b]], m))
                    } else {
                        gpr::GprFactor::new(nalgebra::Dyn(n), nalgebra::Dyn(d), t, y, hp)
                            .map(|f| f.predict_into(qv[[b]], m))
                    };
                    match res {
                        Ok(v) => {
                            *vb = v;
                            None
                        }
                        Err(e) => Some(at(b, e)),
                    }
                })
                .collect();
            if let Some(e) = errors.into_iter().flatten().next() {
                return Err(e);
            }
            let mean = Array2::from_shape_vec((nb, d), mean)
                .map_err(|e| Error::invalid("y_obs", "(B, n, D)", e.to_string()))?;
            let var = Array1::from(var);
            Ok((mean, var))
        })?
        .py_err(py)?;
        Ok((mean.into_pyarray(py), var.into_pyarray(py)))
    })
}

#[pyfunction]
fn gpr_log_marginal_likelihood_grad<'py>(
    py: Python<'py>,
    t_obs: PyReadonlyArrayDyn<'py, f64>,
    y: PyReadonlyArrayDyn<'py, f64>,
    h: f64,
    l: f64,
    s: f64,
    noise: f64,
) -> PyResult<(f64, Bound<'py, PyArray1<f64>>)> {
    no_panic(py, || {
        let t: Vec<f64> = view_nd("t_obs", &t_obs, 1)
            .py_err(py)?
            .iter()
            .copied()
            .collect();
        let yv: Vec<f64> = view_nd("y", &y, 1).py_err(py)?.iter().copied().collect();
        let hp = gpr::GprHyper { h, l, s, noise };
        let (v, g) =
            guarded(py, || gpr::gpr_log_marginal_likelihood_grad(&t, &yv, hp))?.py_err(py)?;
        Ok((v, Array1::from(g.to_vec()).into_pyarray(py)))
    })
}

/// Bounded maximum-likelihood (h, l) of one dimension: from (h, l) and from each row of
/// `starts` (uniforms in [0, 1)^2 mapped to the log box of the bounds); returns (h, l, lml).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn gpr_fit_ml<'py>(
    py: Python<'py>,
    t_obs: PyReadonlyArrayDyn<'py, f64>,
    y: PyReadonlyArrayDyn<'py, f64>,
    kernel: &str,
    h: f64,
    l: f64,
    s: f64,
    noise: f64,
    amp_bounds: (f64, f64),
    l_bounds: (f64, f64),
    starts: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<(f64, f64, f64)> {
    no_panic(py, || {
        let t: Vec<f64> = view_nd("t_obs", &t_obs, 1)
            .py_err(py)?
            .iter()
            .copied()
            .collect();
        let yv: Vec<f64> = view_nd("y", &y, 1).py_err(py)?.iter().copied().collect();
        let sv = view_nd("starts", &starts, 2).py_err(py)?;
        if sv.shape()[1] != 2 {
            return Err(to_pyerr(py, shape_err("starts", "(R, 2)", sv.shape())));
        }
        let bounds = gpr::RefitBounds {
            amp: amp_bounds,
            l: l_bounds,
        };
        bounds.validate().py_err(py)?;
        let (lo, hi) = bounds.log_box();
        let mut st = Vec::with_capacity(sv.shape()[0]);
        for r in 0..sv.shape()[0] {
            let (u0, u1) = (sv[[r, 0]], sv[[r, 1]]);
            if !((0.0..=1.0).contains(&u0) && (0.0..=1.0).contains(&u1)) {
                return Err(to_pyerr(
                    py,
                    Error::invalid("starts", "uniforms in [0, 1]", format!("[{u0}, {u1}]")),
                ));
            }
            st.push([lo[0] + u0 * (hi[0] - lo[0]), lo[1] + u1 * (hi[1] - lo[1])]);
        }
        let kern = gpr::Kernel::from_name(kernel).py_err(py)?;
        let hp = gpr::GprHyper { h, l, s, noise };
        let (fit, lml) =
            guarded(py, || gpr::gpr_fit_ml(&t, &yv, kern, hp, bounds, &st))?.py_err(py)?;
        Ok((fit.h, fit.l, lml))
    })
}

fn abqr(
    a: &PyReadonlyArrayDyn<'_, f64>,
    b: &PyReadonlyArrayDyn<'_, f64>,
    q: &PyReadonlyArrayDyn<'_, f64>,
    r: &PyReadonlyArrayDyn<'_, f64>,
) -> Result<[DMatrix<f64>; 4], Error> {
    Ok([
        dmat(&view_nd("A", a, 2)?),
        dmat(&view_nd("B", b, 2)?),
        dmat(&view_nd("Q", q, 2)?),
        dmat(&view_nd("R", r, 2)?),
    ])
}

#[pyfunction]
fn dare<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    q: PyReadonlyArrayDyn<'py, f64>,
    r: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    no_panic(py, || {
        let [a, b, q, r] = abqr(&a, &b, &q, &r).py_err(py)?;
        let p = guarded(py, || lyapunov::dare(&a, &b, &q, &r))?.py_err(py)?;
        Ok(to_nd2(&p).into_pyarray(py))
    })
}

#[pyfunction]
fn lqr_gain<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    q: PyReadonlyArrayDyn<'py, f64>,
    r: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    no_panic(py, || {
        let [a, b, q, r] = abqr(&a, &b, &q, &r).py_err(py)?;
        let k = guarded(py, || lyapunov::lqr_gain(&a, &b, &q, &r))?.py_err(py)?;
        Ok(to_nd2(&k).into_pyarray(py))
    })
}

#[pyfunction]
fn dlyap<'py>(
    py: Python<'py>,
    ac: PyReadonlyArrayDyn<'py, f64>,
    qz: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    no_panic(py, || {
        let a = dmat(&view_nd("Ac", &ac, 2).py_err(py)?);
        let q = dmat(&view_nd("Qz", &qz, 2).py_err(py)?);
        let z = guarded(py, || lyapunov::dlyap(&a, &q))?.py_err(py)?;
        Ok(to_nd2(&z).into_pyarray(py))
    })
}

#[pyfunction]
fn fit_gain<'py>(
    py: Python<'py>,
    x: PyReadonlyArrayDyn<'py, f64>,
    u: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    no_panic(py, || {
        let xm = dmat(&view_nd("X", &x, 2).py_err(py)?);
        let um = dmat(&view_nd("U", &u, 2).py_err(py)?);
        let phi = guarded(py, || lyapunov::fit_gain(&xm, &um))?.py_err(py)?;
        Ok(to_nd2(&phi).into_pyarray(py))
    })
}

/// The matrices of one Upsilon/Gamma evaluation, in the order of the Python signature.
struct UgShapes {
    d: usize,
    n: usize,
}

fn ug_shapes(mats: &[&[usize]; 7], batched: bool) -> Result<UgShapes, Error> {
    let names = ["A", "B", "Phi", "Z", "Psi", "V", "W"];
    let off = usize::from(batched);
    let sh = |k: usize| &mats[k][off..];
    let d = sh(0)[0];
    let n = sh(1)[1];
    let want = [(d, d), (d, n), (n, d), (d, d), (d, d), (d, d), (d, d)];
    for (k, (r, c)) in want.iter().enumerate() {
        if sh(k) != [*r, *c] {
            return Err(shape_err(names[k], &format!("shape ({r}, {c})"), mats[k]));
        }
    }
    Ok(UgShapes { d, n })
}

fn voi_fixed<const D: usize, const N: usize>(
    m: &[ArrayViewD<'_, f64>],
    eta: &[f64],
    x: &[f64],
    horizon: usize,
) -> f64 {
    use nalgebra::SMatrix;
    let sq = |k: usize| SMatrix::<f64, D, D>::from_fn(|i, j| m[k][[i, j]]);
    let a = sq(0);
    let bm = SMatrix::<f64, D, N>::from_fn(|i, j| m[1][[i, j]]);
    let phi = SMatrix::<f64, N, D>::from_fn(|i, j| m[2][[i, j]]);
    let y = SMatrix::<f64, N, N>::from_fn(|i, j| m[4][[i, j]]);
    let (q, w, psi, v) = (sq(3), sq(5), sq(6), sq(7));
    let look = scheduler::voi::Lookahead::new(&a, &w, horizon);
    let wts = scheduler::voi::Weights { q: &q, y: &y, eta };
    scheduler::voi::value(
        &look,
        &a,
        &bm,
        &phi,
        &wts,
        &SVector::<f64, D>::from_column_slice(x),
        &psi,
        &v,
        &mut scheduler::voi::VoiScratch::default(),
    )
}

/// The value of information of one system over `horizon` slots (scheduler/voi.rs).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn voi_value<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    phi: PyReadonlyArrayDyn<'py, f64>,
    q: PyReadonlyArrayDyn<'py, f64>,
    y: PyReadonlyArrayDyn<'py, f64>,
    w: PyReadonlyArrayDyn<'py, f64>,
    eta: PyReadonlyArrayDyn<'py, f64>,
    x_hat: PyReadonlyArrayDyn<'py, f64>,
    psi: PyReadonlyArrayDyn<'py, f64>,
    v: PyReadonlyArrayDyn<'py, f64>,
    horizon: i64,
) -> PyResult<f64> {
    no_panic(py, || {
        let names = ["A", "B", "Phi", "Q", "Y", "W", "Psi", "V"];
        let arrs = [&a, &b, &phi, &q, &y, &w, &psi, &v];
        let views: Vec<ArrayViewD<'_, f64>> = arrs
            .iter()
            .zip(names)
            .map(|(x, nm)| view_nd(nm, x, 2))
            .collect::<Result<_, _>>()
            .py_err(py)?;
        let d = views[0].shape()[0];
        let n = views[1].shape().get(1).copied().unwrap_or(0);
        fail_if(!(1..=4).contains(&d) || !(1..=2).contains(&n), || {
            Error::invalid(
                "A",
                "1 <= D <= 4 and B of shape (D, N) with 1 <= N <= 2",
                format!("A {:?}, B {:?}", views[0].shape(), views[1].shape()),
            )
        })
        .py_err(py)?;
        let want: [[usize; 2]; 8] = [
            [d, d],
            [d, n],
            [n, d],
            [d, d],
            [n, n],
            [d, d],
            [d, d],
            [d, d],
        ];
        for ((vw, nm), sh) in views.iter().zip(names).zip(want) {
            fail_if(vw.shape() != sh, || {
                shape_err(nm, &format!("shape ({}, {})", sh[0], sh[1]), vw.shape())
            })
            .py_err(py)?;
            tailcore::error::check_finite(nm, vw.iter()).py_err(py)?;
        }
        let mut vecs = Vec::new();
        for (nm, arr) in [("eta", &eta), ("x_hat", &x_hat)] {
            let vw = view_nd(nm, arr, 1).py_err(py)?;
            fail_if(vw.len() != d, || {
                shape_err(nm, &format!("shape ({d},)"), vw.shape())
            })
            .py_err(py)?;
            tailcore::error::check_finite(nm, vw.iter()).py_err(py)?;
            vecs.push(vw.iter().copied().collect::<Vec<f64>>());
        }
        let limit = tailcore::config::VOI_HORIZON_LIMIT as i64;
        fail_if(!(1..=limit).contains(&horizon), || {
            Error::invalid(
                "voi_horizon",
                format!("1 <= H <= {limit} slots"),
                format!("{horizon}"),
            )
        })
        .py_err(py)?;
        let h = horizon as usize;
        let (e, x) = (&vecs[0], &vecs[1]);
        guarded(py, || {
            tailcore::dispatch_dims!(
                (d, n),
                voi_fixed,
                unreachable!("checked: 1 <= D <= 4 and 1 <= N <= 2"),
                &views,
                e,
                x,
                h
            )
        })
    })
}

#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn upsilon_gamma<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    phi: PyReadonlyArrayDyn<'py, f64>,
    z: PyReadonlyArrayDyn<'py, f64>,
    x_hat: PyReadonlyArrayDyn<'py, f64>,
    psi: PyReadonlyArrayDyn<'py, f64>,
    v: PyReadonlyArrayDyn<'py, f64>,
    w: PyReadonlyArrayDyn<'py, f64>,
    zeta: f64,
) -> PyResult<(f64, f64)> {
    no_panic(py, || {
        let names = ["A", "B", "Phi", "Z", "Psi", "V", "W"];
        let arrs = [&a, &b, &phi, &z, &psi, &v, &w];
        let views: Vec<ArrayViewD<'_, f64>> = arrs
            .iter()
            .zip(names)
            .map(|(x, nm)| view_nd(nm, x, 2))
            .collect::<Result<_, _>>()
            .py_err(py)?;
        let shapes: [&[usize]; 7] = std::array::from_fn(|k| views[k].shape());
        let UgShapes { d, .. } = ug_shapes(&shapes, false).py_err(py)?;
        let xv = view_nd("x_hat", &x_hat, 1).py_err(py)?;
        fail_if(xv.len() != d, || {
            shape_err("x_hat", &format!("shape ({d},)"), xv.shape())
        })
        .py_err(py)?;
        for (vw, nm) in views.iter().zip(names) {
            tailcore::error::check_finite(nm, vw.iter()).py_err(py)?;
        }
        tailcore::error::check_finite("x_hat", xv.iter()).py_err(py)?;
        let m: Vec<DMatrix<f64>> = views.iter().map(dmat).collect();
        let x = DVector::from_iterator(d, xv.iter().copied());
        Ok(lyapunov::upsilon_gamma(
            &m[0], &m[1], &m[2], &m[3], &x, &m[4], &m[5], &m[6], zeta,
        ))
    })
}

fn ug_fixed<const D: usize, const N: usize>(
    views: &[ArrayView3<'_, f64>],
    x: &ArrayView2<'_, f64>,
    zeta: f64,
    ups: &mut [f64],
    gam: &mut [f64],
) {
    for bi in 0..ups.len() {
        let sq = |k: usize| SMatrix::<f64, D, D>::from_fn(|i, j| views[k][[bi, i, j]]);
        let bm = OMatrix::<f64, Const<D>, Const<N>>::from_fn(|i, j| views[1][[bi, i, j]]);
        let phi = OMatrix::<f64, Const<N>, Const<D>>::from_fn(|i, j| views[2][[bi, i, j]]);
        let xh = SVector::<f64, D>::from_fn(|i, _| x[[bi, i]]);
        let (u, g) =
            lyapunov::upsilon_gamma(&sq(0), &bm, &phi, &sq(3), &xh, &sq(4), &sq(5), &sq(6), zeta);
        ups[bi] = u;
        gam[bi] = g;
    }
}

type Pair1<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn upsilon_gamma_batch<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    phi: PyReadonlyArrayDyn<'py, f64>,
    z: PyReadonlyArrayDyn<'py, f64>,
    x_hat: PyReadonlyArrayDyn<'py, f64>,
    psi: PyReadonlyArrayDyn<'py, f64>,
    v: PyReadonlyArrayDyn<'py, f64>,
    w: PyReadonlyArrayDyn<'py, f64>,
    zeta: f64,
) -> PyResult<Pair1<'py>> {
    no_panic(py, || {
        let names = ["A", "B", "Phi", "Z", "Psi", "V", "W"];
        let arrs = [&a, &b, &phi, &z, &psi, &v, &w];
        let views: Vec<ArrayView3<'_, f64>> = arrs
            .iter()
            .zip(names)
            .map(|(x, nm)| view_ix::<Ix3>(nm, x, 3))
            .collect::<Result<_, _>>()
            .py_err(py)?;
        let shapes: [&[usize]; 7] = std::array::from_fn(|k| views[k].shape());
        let UgShapes { d, n } = ug_shapes(&shapes, true).py_err(py)?;
        let xv = view_ix::<Ix2>("x_hat", &x_hat, 2).py_err(py)?;
        let nb = xv.shape()[0];
        fail_if(
            xv.shape()[1] != d || views.iter().any(|vw| vw.shape()[0] != nb),
            || {
                shape_err(
                    "x_hat",
                    &format!("shape (batch, {d}) matching the matrices' batch"),
                    xv.shape(),
                )
            },
        )
        .py_err(py)?;
        let (ups, gam) = guarded(py, || -> Result<(Vec<f64>, Vec<f64>), Error> {
            for (vw, nm) in views.iter().zip(names) {
                tailcore::error::check_finite(nm, vw.iter())?;
            }
            tailcore::error::check_finite("x_hat", xv.iter())?;
            let mut ups = vec![0.0; nb];
            let mut gam = vec![0.0; nb];
            match (d, n) {
                (2, 1) => ug_fixed::<2, 1>(&views, &xv, zeta, &mut ups, &mut gam),
                (1, 1) => ug_fixed::<1, 1>(&views, &xv, zeta, &mut ups, &mut gam),
                (3, 1) => ug_fixed::<3, 1>(&views, &xv, zeta, &mut ups, &mut gam),
                (4, 1) => ug_fixed::<4, 1>(&views, &xv, zeta, &mut ups, &mut gam),
                (2, 2) => ug_fixed::<2, 2>(&views, &xv, zeta, &mut ups, &mut gam),
                _ => {
                    for bi in 0..nb {
                        let m: Vec<DMatrix<f64>> = views
                            .iter()
                            .map(|vw| {
                                let s = vw.shape();
                                DMatrix::from_fn(s[1], s[2], |i, j| vw[[bi, i, j]])
                            })
                            .collect();
                        let x = DVector::from_fn(d, |i, _| xv[[bi, i]]);
                        let (u, g) = lyapunov::upsilon_gamma(
                            &m[0], &m[1], &m[2], &m[3], &x, &m[4], &m[5], &m[6], zeta,
                        );
                        ups[bi] = u;
                        gam[bi] = g;
                    }
                }
            }
            Ok((ups, gam))
        })?
        .py_err(py)?;
        Ok((
            Array1::from(ups).into_pyarray(py),
            Array1::from(gam).into_pyarray(py),
        ))
    })
}

#[pyfunction]
fn g_l(upsilon: f64, gamma: f64) -> f64 {
    lyapunov::g_l(upsilon, gamma)
}

fn order(p: usize, d: usize, q: usize) -> arima::ArimaOrder {
    arima::ArimaOrder { p, d, q }
}

#[pyfunction]
#[pyo3(signature = (y, p, d, q, init=None))]
fn arima_fit<'py>(
    py: Python<'py>,
    y: PyReadonlyArrayDyn<'py, f64>,
    p: usize,
    d: usize,
    q: usize,
    init: Option<PyReadonlyArrayDyn<'py, f64>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    no_panic(py, || {
        let yv: Vec<f64> = view_nd("y", &y, 1).py_err(py)?.iter().copied().collect();
        let ini: Option<Vec<f64>> = match &init {
            Some(a) => Some(view_nd("init", a, 1).py_err(py)?.iter().copied().collect()),
            None => None,
        };
        let params =
            guarded(py, || arima::arima_fit(&yv, order(p, d, q), ini.as_deref()))?.py_err(py)?;
        Ok(Array1::from(params).into_pyarray(py))
    })
}

#[pyfunction]
#[pyo3(signature = (y, p, d, q, params=None))]
fn arima_forecast<'py>(
    py: Python<'py>,
    y: PyReadonlyArrayDyn<'py, f64>,
    p: usize,
    d: usize,
    q: usize,
    params: Option<PyReadonlyArrayDyn<'py, f64>>,
) -> PyResult<f64> {
    no_panic(py, || {
        let yv: Vec<f64> = view_nd("y", &y, 1).py_err(py)?.iter().copied().collect();
        let prm: Option<Vec<f64>> = match &params {
            Some(a) => Some(
                view_nd("params", a, 1)
                    .py_err(py)?
                    .iter()
                    .copied()
                    .collect(),
            ),
            None => None,
        };
        guarded(py, || {
            arima::arima_forecast(&yv, order(p, d, q), prm.as_deref())
        })?
        .py_err(py)
    })
}

#[pyfunction]
fn dbm_to_mw(dbm: f64) -> f64 {
    channel::dbm_to_mw(dbm)
}

#[pyfunction]
fn mw_to_dbm(mw: f64) -> f64 {
    channel::mw_to_dbm(mw)
}

#[pyfunction]
fn db_to_linear(db: f64) -> f64 {
    channel::db_to_linear(db)
}

pub(crate) fn channel_kind(name: &str) -> Result<channel::ChannelKind, Error> {
    channel::ChannelKind::from_name(name)
}

#[pyfunction]
fn channel_from_normals<'py>(
    py: Python<'py>,
    kind: &str,
    z: PyReadonlyArrayDyn<'py, f64>,
    omega: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, f64)> {
    no_panic(py, || {
        let k = channel_kind(kind).py_err(py)?;
        let om = view_nd("omega", &omega, 2).py_err(py)?;
        let d = om.shape()[0];
        fail_if(om.shape()[1] != d, || {
            shape_err("omega", "a square matrix", om.shape())
        })
        .py_err(py)?;
        let zv: Vec<f64> = z.as_array().iter().copied().collect();
        if zv.len() != k.normals_per_draw(d) {
            return Err(to_pyerr(
                py,
                Error::invalid(
                    "z",
                    format!("{} normals", k.normals_per_draw(d)),
                    format!("{}", zv.len()),
                ),
            ));
        }
        let omv: Vec<f64> = om.iter().copied().collect();
        let rows = k.rows(d);
        let mut f = vec![0.0; rows * d];
        let h2 = channel::channel_from_normals(k, d, &zv, &omv, &mut f);
        let fa = Array2::from_shape_vec((rows, d), f).expect("rows * d values");
        Ok((fa.into_pyarray(py), h2))
    })
}

#[pyfunction]
fn snr(p: f64, h_fro2: f64, n0: f64, bandwidth: f64) -> f64 {
    channel::snr(p, h_fro2, n0, bandwidth)
}

pub(crate) fn power_policy(name: &str, p_fixed: f64) -> Result<channel::PowerPolicy, Error> {
    Ok(channel::PowerPolicy::new(
        channel::PowerKind::from_name(name)?,
        p_fixed,
    ))
}

#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn transmit_power(
    py: Python<'_>,
    policy: &str,
    h_fro2: f64,
    gamma0: f64,
    n0: f64,
    bandwidth: f64,
    p_max: f64,
    p_fixed: f64,
) -> PyResult<(f64, bool)> {
    no_panic(py, || {
        let pol = power_policy(policy, p_fixed).py_err(py)?;
        Ok(channel::transmit_power(
            pol, h_fro2, gamma0, n0, bandwidth, p_max,
        ))
    })
}

#[pyfunction]
fn round_robin(py: Python<'_>, k: i64, num_systems: i64) -> PyResult<usize> {
    no_panic(py, || {
        if num_systems < 1 {
            return Err(to_pyerr(
                py,
                Error::invalid("num_systems", "M >= 1", format!("{num_systems}")),
            ));
        }
        if k < 0 {
            return Err(to_pyerr(
                py,
                Error::invalid("k", "a slot index >= 0", format!("{k}")),
            ));
        }
        Ok(scheduler::round_robin(k as usize, num_systems as usize))
    })
}

type CaOut<'py> = (i64, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);

#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn control_aware_step<'py>(
    py: Python<'py>,
    queues: PyReadonlyArrayDyn<'py, f64>,
    beta: PyReadonlyArrayDyn<'py, f64>,
    p_hat: PyReadonlyArrayDyn<'py, f64>,
    eligible: PyReadonlyArrayDyn<'py, bool>,
    gl: PyReadonlyArrayDyn<'py, f64>,
    v: f64,
    psi_beta: f64,
    psi_p: f64,
    b_max: f64,
) -> PyResult<CaOut<'py>> {
    no_panic(py, || {
        let qv = view_nd("queues", &queues, 2).py_err(py)?;
        let m = qv.shape()[0];
        fail_if(qv.shape()[1] != 3, || {
            shape_err("queues", &format!("shape ({m}, 3)"), qv.shape())
        })
        .py_err(py)?;
        let vec1 = |name: &str, a: &PyReadonlyArrayDyn<'py, f64>| -> Result<Vec<f64>, Error> {
            let vw = view_nd(name, a, 1)?;
            if vw.len() != m {
                return Err(shape_err(name, &format!("shape ({m},)"), vw.shape()));
            }
            tailcore::error::check_finite(name, vw.iter())?;
            Ok(vw.iter().copied().collect())
        };
        let mut bt = vec1("beta", &beta).py_err(py)?;
        let ph = vec1("p_hat", &p_hat).py_err(py)?;
        let glv = vec1("gl", &gl).py_err(py)?;
        let el: Vec<bool> = eligible.as_array().iter().copied().collect();
        if el.len() != m {
            return Err(to_pyerr(
                py,
                Error::invalid("eligible", format!("{m} entries"), format!("{}", el.len())),
            ));
        }
        tailcore::error::check_finite("queues", qv.iter()).py_err(py)?;
        if qv.iter().any(|&x| x < 0.0) {
            return Err(to_pyerr(
                py,
                Error::invalid("queues", "non-negative virtual queues", "a negative entry"),
            ));
        }
        tailcore::error::check_positive("v", v).py_err(py)?;
        if !(b_max.is_finite() && b_max >= 1.0) {
            return Err(to_pyerr(
                py,
                Error::invalid(
                    "b_max",
                    "B_max >= 1 (the AoI auxiliary variable lies in [1, B_max])",
                    format!("{b_max}"),
                ),
            ));
        }
        for (nm, val) in [("psi_beta", psi_beta), ("psi_p", psi_p)] {
            tailcore::error::check_nonnegative(nm, val).py_err(py)?;
        }
        let mut q: Vec<scheduler::Queues> = (0..m)
            .map(|i| scheduler::Queues {
                qb: qv[[i, 0]],
                qp: qv[[i, 1]],
                qc: qv[[i, 2]],
            })
            .collect();
        let prm = scheduler::CaParams {
            v,
            psi_beta,
            psi_p,
            b_max,
        };
        let mut w = vec![0.0; m];
        let chosen = scheduler::control_aware_step(&mut q, &mut bt, &ph, &el, &glv, &mut w, &prm);
        let qa = Array2::from_shape_fn((m, 3), |(i, j)| [q[i].qb, q[i].qp, q[i].qc][j]);
        Ok((
            chosen.map_or(-1, |c| c as i64),
            qa.into_pyarray(py),
            Array1::from(bt).into_pyarray(py),
        ))
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(mmse, m)?)?;
    m.add_function(wrap_pyfunction!(mmse_batch, m)?)?;
    m.add_function(wrap_pyfunction!(periodic_kernel, m)?)?;
    m.add_function(wrap_pyfunction!(gpr_predict, m)?)?;
    m.add_function(wrap_pyfunction!(gpr_predict_batch, m)?)?;
    m.add_function(wrap_pyfunction!(gpr_log_marginal_likelihood_grad, m)?)?;
    m.add_function(wrap_pyfunction!(gpr_fit_ml, m)?)?;
    m.add_function(wrap_pyfunction!(dare, m)?)?;
    m.add_function(wrap_pyfunction!(lqr_gain, m)?)?;
    m.add_function(wrap_pyfunction!(dlyap, m)?)?;
    m.add_function(wrap_pyfunction!(fit_gain, m)?)?;
    m.add_function(wrap_pyfunction!(upsilon_gamma, m)?)?;
    m.add_function(wrap_pyfunction!(upsilon_gamma_batch, m)?)?;
    m.add_function(wrap_pyfunction!(g_l, m)?)?;
    m.add_function(wrap_pyfunction!(arima_fit, m)?)?;
    m.add_function(wrap_pyfunction!(arima_forecast, m)?)?;
    m.add_function(wrap_pyfunction!(dbm_to_mw, m)?)?;
    m.add_function(wrap_pyfunction!(mw_to_dbm, m)?)?;
    m.add_function(wrap_pyfunction!(db_to_linear, m)?)?;
    m.add_function(wrap_pyfunction!(channel_from_normals, m)?)?;
    m.add_function(wrap_pyfunction!(snr, m)?)?;
    m.add_function(wrap_pyfunction!(transmit_power, m)?)?;
    m.add_function(wrap_pyfunction!(round_robin, m)?)?;
    m.add_function(wrap_pyfunction!(control_aware_step, m)?)?;
    m.add_function(wrap_pyfunction!(voi_value, m)?)?;
    Ok(())
}
