//! Bindings of the RL control environment: batched plant steps (`env_step`) and native policy
//! evaluation (`policy_actions`, `policy_offline_gain`), arrays in and out.

use crate::sim::policy;
use crate::{fail_if, guarded, no_panic, to_pyerr, IntoPy};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tailcore::config::{PlantKind, PlantModel, TailKind};
use tailcore::Error;

type EnvOut<'py> = (
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, numpy::PyArray1<f64>>,
    Bound<'py, numpy::PyArray1<f64>>,
);

/// Steps E environments of one plant at once (the RL vector env), GIL released.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn env_step<'py>(
    py: Python<'py>,
    plant: &str,
    alpha: f64,
    b_freq: f64,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    w_factor: PyReadonlyArrayDyn<'py, f64>,
    q: PyReadonlyArrayDyn<'py, f64>,
    y: PyReadonlyArrayDyn<'py, f64>,
    eta: PyReadonlyArrayDyn<'py, f64>,
    x: PyReadonlyArrayDyn<'py, f64>,
    u: PyReadonlyArrayDyn<'py, f64>,
    z: PyReadonlyArrayDyn<'py, f64>,
    u_min: f64,
    u_max: f64,
    tail: &str,
) -> PyResult<EnvOut<'py>> {
    no_panic(py, || {
        let tail = TailKind::from_name(tail).py_err(py)?;
        let kind = PlantKind::new(PlantModel::from_name(plant).py_err(py)?, alpha, b_freq);
        let xv = crate::view_nd("x", &x, 2).py_err(py)?;
        let (e, d) = (xv.shape()[0], xv.shape()[1]);
        let uv = crate::view_nd("u", &u, 2).py_err(py)?;
        let n = uv.shape()[1];
        let flat = |v: &PyReadonlyArrayDyn<'py, f64>| -> Vec<f64> {
            v.as_array().iter().copied().collect()
        };
        let (av, bv, lv, qv, yv, ev) = (
            flat(&a),
            flat(&b),
            flat(&w_factor),
            flat(&q),
            flat(&y),
            flat(&eta),
        );
        let (xf, uf, zf): (Vec<f64>, Vec<f64>, Vec<f64>) = (
            xv.iter().copied().collect(),
            uv.iter().copied().collect(),
            flat(&z),
        );
        let (xn, costs) = guarded(py, || -> Result<(Vec<f64>, Vec<f64>), Error> {
            let env = tailcore::plant::EnvBatch {
                plant: kind,
                a: &av,
                b: &bv,
                w_factor: &lv,
                q: &qv,
                y: &yv,
                eta: &ev,
                tail,
                u_min,
                u_max,
            };
            let mut xn = vec![0.0; e * d];
            let mut costs = vec![0.0; 2 * e];
            tailcore::plant::env_step(&env, d, n, &xf, &uf, &zf, &mut xn, &mut costs)?;
            Ok((xn, costs))
        })?
        .py_err(py)?;
        let xa = Array2::from_shape_vec((e, d), xn)
            .map_err(|er| to_pyerr(py, Error::invalid("x", "(E, D)", er.to_string())))?;
        let stab = Array1::from_iter((0..e).map(|i| costs[2 * i]));
        let ctrl = Array1::from_iter((0..e).map(|i| costs[2 * i + 1]));
        Ok((
            xa.into_pyarray(py),
            stab.into_pyarray(py),
            ctrl.into_pyarray(py),
        ))
    })
}

/// Evaluates a policy spec natively on inputs `x` (B, D + extra): the state, then the features of
/// the policy's `observation`. The actions (B, N), clipped to [u_min, u_max].
#[pyfunction]
fn policy_actions<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyDict>,
    x: PyReadonlyArrayDyn<'py, f64>,
    n: usize,
    u_min: f64,
    u_max: f64,
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    no_panic(py, || {
        let pol = policy(py, spec)?;
        let xv = crate::view_nd("x", &x, 2).py_err(py)?;
        let (b, width) = (xv.shape()[0], xv.shape()[1]);
        let extra = pol.input().extra();
        fail_if(width < extra, || {
            Error::invalid(
                "x",
                format!(
                    "(B, D + {extra}) inputs for observation '{}'",
                    pol.input().name()
                ),
                format!("shape {:?}", xv.shape()),
            )
        })
        .py_err(py)?;
        let d = width - extra;
        pol.validate(d, n).py_err(py)?;
        tailcore::error::check_finite("x", xv.iter()).py_err(py)?;
        let xf: Vec<f64> = xv.iter().copied().collect();
        let out = guarded(py, || {
            let mut out = vec![0.0; b * n];
            let mut buf = (Vec::new(), Vec::new());
            for i in 0..b {
                pol.action(
                    &xf[i * width..(i + 1) * width],
                    u_min,
                    u_max,
                    &mut out[i * n..(i + 1) * n],
                    &mut buf,
                );
            }
            out
        })?;
        let arr = Array2::from_shape_vec((b, n), out)
            .map_err(|e| to_pyerr(py, Error::invalid("x", "(B, D)", e.to_string())))?;
        Ok(arr.into_pyarray(py))
    })
}

/// The policy's offline linear fit Phi (N, D) used before 20 (state, action) pairs exist.
#[pyfunction]
fn policy_offline_gain<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyDict>,
    d: usize,
    n: usize,
    u_min: f64,
    u_max: f64,
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    no_panic(py, || {
        let pol = policy(py, spec)?;
        pol.validate(d, n).py_err(py)?;
        let g = pol.offline_gain(d, n, u_min, u_max);
        let arr = Array2::from_shape_vec((n, d), g)
            .map_err(|e| to_pyerr(py, Error::invalid("policy", "(N, D) gain", e.to_string())))?;
        Ok(arr.into_pyarray(py))
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(policy_actions, m)?)?;
    m.add_function(wrap_pyfunction!(policy_offline_gain, m)?)?;
    m.add_function(wrap_pyfunction!(env_step, m)?)
}
