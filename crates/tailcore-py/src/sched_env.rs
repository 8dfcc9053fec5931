//! Binding of the scheduling environment: one call per batched step, arrays in and out, the GIL
//! released while the core steps every environment.

use crate::{guarded, no_panic, to_pyerr, IntoPy};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::Mutex;
use tailcore::sched_env::{SchedEnvBatch, OBS_COLS};
use tailcore::Error;

/// A batch of scheduling environments stepped in the core (`tailwncs.rl.scheduling`).
#[pyclass(module = "tailwncs._tailcore")]
pub struct SchedulingCore {
    inner: Mutex<SchedEnvBatch>,
    n_envs: usize,
    max_systems: usize,
    max_channels: usize,
}

impl SchedulingCore {
    fn batch(&self) -> std::sync::MutexGuard<'_, SchedEnvBatch> {
        // A panic is caught at the binding and never leaves the batch half-stepped for a later
        // call to observe, so a poisoned lock still holds a usable batch.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl SchedulingCore {
    /// Environments from simulation configs (`tailwncs.sim.core_input` of `build_config`), one
    /// each; observations padded to `max_systems` rows. `injected` (tests): per config its
    /// injected draws or None; episode r of an environment then draws run r mod R of them. With
    /// `n_envs`, the configs are a pool: `n_envs` environments, episode j of environment i on
    /// config (i + j n_envs) mod P (`SchedEnvBatch::pooled`).
    #[new]
    #[pyo3(signature = (configs, max_systems, injected = None, n_envs = None))]
    fn new(
        py: Python<'_>,
        configs: &Bound<'_, PyList>,
        max_systems: usize,
        injected: Option<&Bound<'_, PyList>>,
        n_envs: Option<usize>,
    ) -> PyResult<Self> {
        no_panic(py, || {
            if let Some(inj) = injected {
                if inj.len() != configs.len() {
                    return Err(to_pyerr(
                        py,
                        Error::invalid(
                            "injected",
                            format!("one entry per environment ({})", configs.len()),
                            format!("{}", inj.len()),
                        ),
                    ));
                }
            }
            let mut cfgs = Vec::with_capacity(configs.len());
            for (i, c) in configs.iter().enumerate() {
                let inj = match injected {
                    Some(list) => {
                        let item = list.get_item(i)?;
                        if item.is_none() {
                            None
                        } else {
                            Some(item.cast_into::<PyDict>().map_err(PyErr::from)?)
                        }
                    }
                    None => None,
                };
                cfgs.push(crate::sim::build_config(py, &c, inj.as_ref())?);
            }
            let batch = guarded(py, || match n_envs {
                Some(e) => SchedEnvBatch::pooled(cfgs, e, max_systems),
                None => SchedEnvBatch::new(cfgs, max_systems),
            })?
            .py_err(py)?;
            Ok(SchedulingCore {
                n_envs: batch.n_envs(),
                max_systems: batch.max_systems(),
                max_channels: batch.max_channels(),
                inner: Mutex::new(batch),
            })
        })
    }

    #[getter]
    fn n_envs(&self) -> usize {
        self.n_envs
    }

    #[getter]
    fn max_systems(&self) -> usize {
        self.max_systems
    }

    #[getter]
    fn max_channels(&self) -> usize {
        self.max_channels
    }

    /// Each environment's M in its current episode (a pooled batch's change at resets).
    #[getter]
    fn systems(&self) -> Vec<usize> {
        self.batch().systems()
    }

    /// Each environment's C in its current episode.
    #[getter]
    fn channels(&self) -> Vec<usize> {
        self.batch().channels()
    }

    /// Makes every environment's next reset begin episode `first_episode`.
    fn restart(&self, first_episode: u64) {
        self.batch().restart(first_episode);
    }

    /// Resets every environment: observations (E, max_systems, 7).
    fn reset<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        no_panic(py, || {
            let (e, mx) = (self.n_envs, self.max_systems);
            let mut obs = vec![0.0; e * mx * OBS_COLS];
            let mut batch = self.batch();
            let b = &mut *batch;
            guarded(py, || b.reset(&mut obs))?.py_err(py)?;
            shaped(py, obs, (e, mx, OBS_COLS))
        })
    }

    /// One slot of every environment; `actions` (E, L) int64 rankings (L >= 1). Returns a dict
    /// of obs, terminal_obs (E, max_systems, 7), costs (E, max_systems, 2), scheduled and
    /// success (E, max_channels), reward, terminated and truncated (E,).
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, i64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        no_panic(py, || {
            let (e, mx, cx) = (self.n_envs, self.max_systems, self.max_channels);
            let a = actions.as_array();
            if a.shape()[0] != e || a.shape()[1] == 0 {
                return Err(to_pyerr(
                    py,
                    Error::invalid(
                        "actions",
                        format!("an ({e}, L) array of rankings, L >= 1"),
                        format!("shape {:?}", a.shape()),
                    ),
                ));
            }
            let acts: Vec<i64> = a.iter().copied().collect();
            let per = mx * OBS_COLS;
            let mut obs = vec![0.0; e * per];
            let mut term_obs = vec![0.0; e * per];
            let mut costs = vec![0.0; e * mx * 2];
            let mut scheduled = vec![-1i64; e * cx];
            let mut success = vec![false; e * cx];
            let mut rewards = vec![0.0; e];
            let mut terminated = vec![false; e];
            let mut truncated = vec![false; e];
            let mut batch = self.batch();
            let b = &mut *batch;
            guarded(py, || {
                b.step(
                    &acts,
                    &mut obs,
                    &mut term_obs,
                    &mut costs,
                    &mut scheduled,
                    &mut success,
                    &mut rewards,
                    &mut terminated,
                    &mut truncated,
                )
            })?
            .py_err(py)?;
            let out = PyDict::new(py);
            out.set_item("obs", shaped(py, obs, (e, mx, OBS_COLS))?)?;
            out.set_item("terminal_obs", shaped(py, term_obs, (e, mx, OBS_COLS))?)?;
            out.set_item("costs", shaped(py, costs, (e, mx, 2))?)?;
            let two = |v: Vec<i64>| Array2::from_shape_vec((e, cx), v);
            let layout = |err: numpy::ndarray::ShapeError| {
                to_pyerr(py, Error::invalid("output", "whole rows", err.to_string()))
            };
            out.set_item(
                "scheduled",
                two(scheduled).map_err(layout)?.into_pyarray(py),
            )?;
            out.set_item(
                "success",
                Array2::from_shape_vec((e, cx), success)
                    .map_err(layout)?
                    .into_pyarray(py),
            )?;
            out.set_item("reward", Array1::from(rewards).into_pyarray(py))?;
            out.set_item("terminated", Array1::from(terminated).into_pyarray(py))?;
            out.set_item("truncated", Array1::from(truncated).into_pyarray(py))?;
            Ok(out)
        })
    }
}

fn shaped<'py>(
    py: Python<'py>,
    v: Vec<f64>,
    shape: (usize, usize, usize),
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    Array3::from_shape_vec(shape, v)
        .map(|a| a.into_pyarray(py))
        .map_err(|err| to_pyerr(py, Error::invalid("output", "whole rows", err.to_string())))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<SchedulingCore>()
}
