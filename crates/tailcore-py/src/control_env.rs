//! Bindings of the RL control environment: batched plant steps (`env_step`), the information
//! stage with its plants (`InformationCore`, one call per batched step) and native policy
//! evaluation (`policy_actions`, `policy_offline_gain`), arrays in and out.

use crate::sim::policy;
use crate::{fail_if, guarded, no_panic, to_pyerr, IntoPy};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Mutex;
use tailcore::channel::{ChannelKind, PowerKind, PowerPolicy};
use tailcore::config::{ChannelConfig, PlantKind, PredictorKind, ReceiverKind, TailKind};
use tailcore::gpr::{GprHyper, Kernel};
use tailcore::information::{InfoBatch, InfoSpec, SlotDraws, SlotOut};
use tailcore::observation::PolicyInput;
use tailcore::Error;

type EnvOut<'py> = (
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, numpy::PyArray1<f64>>,
    Bound<'py, numpy::PyArray1<f64>>,
);

/// Steps E environments of one plant at once (the RL vector env), GIL released. `plant` is the
/// plant's wire mapping with its parameters (`SystemConfig.plant_wire`).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn env_step<'py>(
    py: Python<'py>,
    plant: &Bound<'py, PyAny>,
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
        let kind: PlantKind = crate::from_py(py, plant)?;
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

/// The plant of an `InformationCore`, owned (`tailcore::plant::EnvBatch` borrows it per call).
struct PlantArrays {
    kind: PlantKind,
    a: Vec<f64>,
    b: Vec<f64>,
    w_factor: Vec<f64>,
    q: Vec<f64>,
    y: Vec<f64>,
    eta: Vec<f64>,
    tail: TailKind,
    u_min: f64,
    u_max: f64,
}

impl PlantArrays {
    fn batch(&self) -> tailcore::plant::EnvBatch<'_> {
        tailcore::plant::EnvBatch {
            plant: self.kind,
            a: &self.a,
            b: &self.b,
            w_factor: &self.w_factor,
            q: &self.q,
            y: &self.y,
            eta: &self.eta,
            tail: self.tail,
            u_min: self.u_min,
            u_max: self.u_max,
        }
    }
}

/// The training environments' information stage with their plants (`tailcore::information`),
/// a batch of `n_envs` environments of one plant (`tailwncs.rl.information`).
#[pyclass(module = "tailwncs._tailcore")]
pub struct InformationCore {
    inner: Mutex<InfoBatch>,
    plant: PlantArrays,
    n_envs: usize,
    d: usize,
    n: usize,
    obs_dim: usize,
    link_draws: usize,
}

fn flat(v: &PyReadonlyArrayDyn<'_, f64>) -> Vec<f64> {
    v.as_array().iter().copied().collect()
}

/// A 2-dimensional input of `rows` rows of `cols` values, flattened.
fn rows_of(
    name: &str,
    a: &PyReadonlyArrayDyn<'_, f64>,
    rows: usize,
    cols: usize,
) -> Result<Vec<f64>, Error> {
    let v = crate::view_nd(name, a, 2)?;
    crate::fail_if(v.shape() != [rows, cols], || {
        crate::shape_err(name, &format!("shape ({rows}, {cols})"), v.shape())
    })?;
    Ok(v.iter().copied().collect())
}

fn flags(name: &str, a: &PyReadonlyArrayDyn<'_, bool>, rows: usize) -> Result<Vec<bool>, Error> {
    let v = a.as_array();
    crate::fail_if(v.shape() != [rows], || {
        crate::shape_err(name, &format!("shape ({rows},)"), v.shape())
    })?;
    Ok(v.iter().copied().collect())
}

/// What a slot gives, owned until it goes to Python.
struct Slots {
    obs: Vec<f64>,
    beta: Vec<f64>,
    acts: Vec<bool>,
    received: Vec<bool>,
    used: Vec<f64>,
    cov: Vec<f64>,
}

impl Slots {
    fn new(rows: usize, obs_dim: usize, d: usize) -> Self {
        Slots {
            obs: vec![0.0; rows * obs_dim],
            beta: vec![0.0; rows],
            acts: vec![false; rows],
            received: vec![false; rows],
            used: vec![0.0; rows * d],
            cov: vec![0.0; rows * d * d],
        }
    }

    fn out(&mut self) -> SlotOut<'_> {
        SlotOut {
            obs: &mut self.obs,
            beta: &mut self.beta,
            acts: &mut self.acts,
            received: &mut self.received,
            used: &mut self.used,
            cov: &mut self.cov,
        }
    }

    fn into_dict<'py>(
        self,
        py: Python<'py>,
        obs_dim: usize,
        d: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let rows = self.beta.len();
        let layout = |e: numpy::ndarray::ShapeError| {
            to_pyerr(py, Error::invalid("output", "whole rows", e.to_string()))
        };
        let out = PyDict::new(py);
        out.set_item(
            "obs",
            Array2::from_shape_vec((rows, obs_dim), self.obs)
                .map_err(layout)?
                .into_pyarray(py),
        )?;
        out.set_item("beta", Array1::from(self.beta).into_pyarray(py))?;
        out.set_item("acts", Array1::from(self.acts).into_pyarray(py))?;
        out.set_item("received", Array1::from(self.received).into_pyarray(py))?;
        out.set_item(
            "used",
            Array2::from_shape_vec((rows, d), self.used)
                .map_err(layout)?
                .into_pyarray(py),
        )?;
        out.set_item(
            "cov",
            Array3::from_shape_vec((rows, d, d), self.cov)
                .map_err(layout)?
                .into_pyarray(py),
        )?;
        Ok(out)
    }
}

impl InformationCore {
    fn batch(&self) -> std::sync::MutexGuard<'_, InfoBatch> {
        // A panic is caught at the binding and never leaves the batch half-stepped for a later
        // call to observe, so a poisoned lock still holds a usable batch.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl InformationCore {
    /// `n_envs` environments of one plant (the arguments of `env_step`), the controller's model
    /// noise `w`, its `predictor` and policy input `observation`, the GPR predictors' kernel,
    /// (h, l, s, noise) and window, and the uplink: `channel`, `power` (`p`, `p_max` in mW),
    /// `n0`, `bandwidth`, the linear SNR threshold `gamma0`, `omega`, the receiver prior `s` and
    /// the system's mean channel power `gain` (its path loss).
    #[new]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        n_envs: usize,
        plant: &Bound<'_, PyAny>,
        a: PyReadonlyArrayDyn<'_, f64>,
        b: PyReadonlyArrayDyn<'_, f64>,
        w: PyReadonlyArrayDyn<'_, f64>,
        w_factor: PyReadonlyArrayDyn<'_, f64>,
        q: PyReadonlyArrayDyn<'_, f64>,
        y: PyReadonlyArrayDyn<'_, f64>,
        eta: PyReadonlyArrayDyn<'_, f64>,
        tail: &str,
        u_min: f64,
        u_max: f64,
        predictor: &str,
        observation: &str,
        gpr_kernel: &str,
        gpr_hyper: (f64, f64, f64, f64),
        gpr_window: usize,
        channel: &str,
        power: &str,
        p: f64,
        p_max: f64,
        n0: f64,
        bandwidth: f64,
        gamma0: f64,
        omega: PyReadonlyArrayDyn<'_, f64>,
        s: PyReadonlyArrayDyn<'_, f64>,
        gain: f64,
    ) -> PyResult<Self> {
        no_panic(py, || {
            let av = crate::view_nd("a", &a, 2).py_err(py)?;
            let bv = crate::view_nd("b", &b, 2).py_err(py)?;
            let (d, n) = (av.shape()[0], bv.shape()[1]);
            let plant_arrays = PlantArrays {
                kind: crate::from_py(py, plant)?,
                a: flat(&a),
                b: flat(&b),
                w_factor: flat(&w_factor),
                q: flat(&q),
                y: flat(&y),
                eta: flat(&eta),
                tail: TailKind::from_name(tail).py_err(py)?,
                u_min,
                u_max,
            };
            let (h, l, sp, noise) = gpr_hyper;
            let spec = InfoSpec {
                d,
                n,
                a: plant_arrays.a.clone(),
                b: plant_arrays.b.clone(),
                plant: plant_arrays.kind,
                w: flat(&w),
                predictor: PredictorKind::from_name(predictor).py_err(py)?,
                gpr_kernel: Kernel::from_name(gpr_kernel).py_err(py)?,
                gpr_hyper: GprHyper { h, l, s: sp, noise },
                gpr_window,
                input: PolicyInput::from_name(observation).py_err(py)?,
                channel: ChannelConfig {
                    kind: ChannelKind::from_name(channel).py_err(py)?,
                    channels: 1,
                    power: PowerPolicy::new(PowerKind::from_name(power).py_err(py)?, p),
                    p_max_mw: p_max,
                    n0,
                    bandwidth,
                    gamma0,
                    omega_obs: flat(&omega),
                    s_prior: flat(&s),
                    receiver: ReceiverKind::Mmse,
                    // The training environments' uplink is i.i.d. block fading (eq. 2).
                    fading_rho: 0.0,
                },
                gain,
            };
            let batch = guarded(py, || InfoBatch::new(spec, n_envs))?.py_err(py)?;
            Ok(InformationCore {
                n_envs,
                d,
                n,
                obs_dim: batch.obs_dim(),
                link_draws: batch.link_draws(),
                inner: Mutex::new(batch),
                plant: plant_arrays,
            })
        })
    }

    #[getter]
    fn n_envs(&self) -> usize {
        self.n_envs
    }

    /// Inputs of the policy: D, then the observation's features.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Normals of a slot of the system: the fading's, then the receiver's.
    #[getter]
    fn link_draws(&self) -> usize {
        self.link_draws
    }

    /// Starts environments `envs` at slot 0 from the known states `x0` (len(envs), D), with the
    /// slot's draws (`scheduled` (len(envs),) bool, `link` (len(envs), link_draws)). Returns a
    /// dict of obs (len(envs), obs_dim), beta, acts, received (len(envs),), used (len(envs), D)
    /// and cov (len(envs), D, D).
    fn reset<'py>(
        &self,
        py: Python<'py>,
        envs: Vec<usize>,
        x0: PyReadonlyArrayDyn<'py, f64>,
        scheduled: PyReadonlyArrayDyn<'py, bool>,
        link: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        no_panic(py, || {
            let rows = envs.len();
            let x0v = rows_of("x0", &x0, rows, self.d).py_err(py)?;
            let sched = flags("scheduled", &scheduled, rows).py_err(py)?;
            let linkv = rows_of("link", &link, rows, self.link_draws).py_err(py)?;
            let mut slots = Slots::new(rows, self.obs_dim, self.d);
            let mut batch = self.batch();
            let bt = &mut *batch;
            guarded(py, || {
                let draws = SlotDraws {
                    scheduled: &sched,
                    link: &linkv,
                };
                bt.reset(&envs, &x0v, draws, slots.out())
            })?
            .py_err(py)?;
            slots.into_dict(py, self.obs_dim, self.d)
        })
    }

    /// One step of every environment: the plants step from `x` (E, D) with the actions `u`
    /// (E, N; 0 where the controller does not act, clipped) and the noise `z` (E, D), then the
    /// next slot's information with its draws (`scheduled` (E,), `link` (E, link_draws)).
    /// Returns the dict of `reset` with x_next (E, D), stability_cost and control_cost (E,).
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArrayDyn<'py, f64>,
        u: PyReadonlyArrayDyn<'py, f64>,
        z: PyReadonlyArrayDyn<'py, f64>,
        scheduled: PyReadonlyArrayDyn<'py, bool>,
        link: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        no_panic(py, || {
            let (e, d) = (self.n_envs, self.d);
            let xv = rows_of("x", &x, e, d).py_err(py)?;
            let uv = rows_of("u", &u, e, self.n).py_err(py)?;
            let zv = rows_of("z", &z, e, d).py_err(py)?;
            let sched = flags("scheduled", &scheduled, e).py_err(py)?;
            let linkv = rows_of("link", &link, e, self.link_draws).py_err(py)?;
            let mut slots = Slots::new(e, self.obs_dim, d);
            let mut xn = vec![0.0; e * d];
            let mut costs = vec![0.0; 2 * e];
            let mut batch = self.batch();
            let bt = &mut *batch;
            let plant = &self.plant;
            guarded(py, || {
                let draws = SlotDraws {
                    scheduled: &sched,
                    link: &linkv,
                };
                bt.step(
                    &plant.batch(),
                    &xv,
                    &uv,
                    &zv,
                    draws,
                    &mut xn,
                    &mut costs,
                    slots.out(),
                )
            })?
            .py_err(py)?;
            let out = slots.into_dict(py, self.obs_dim, d)?;
            let xa = Array2::from_shape_vec((e, d), xn)
                .map_err(|er| to_pyerr(py, Error::invalid("x", "(E, D)", er.to_string())))?;
            out.set_item("x_next", xa.into_pyarray(py))?;
            let stab = Array1::from_iter((0..e).map(|i| costs[2 * i]));
            let ctrl = Array1::from_iter((0..e).map(|i| costs[2 * i + 1]));
            out.set_item("stability_cost", stab.into_pyarray(py))?;
            out.set_item("control_cost", ctrl.into_pyarray(py))?;
            Ok(out)
        })
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(policy_actions, m)?)?;
    m.add_function(wrap_pyfunction!(policy_offline_gain, m)?)?;
    m.add_function(wrap_pyfunction!(env_step, m)?)?;
    m.add_class::<InformationCore>()
}
