//! Binding of the whole-horizon simulator: one call per simulation, arrays in and out.

use crate::{no_panic, to_pyerr, IntoPy};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tailcore::config::{Injected, SimConfig};
use tailcore::policy::Policy;
use tailcore::sim;
use tailcore::Error;

/// A float64 array flattened in row-major order.
fn array(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<f64>> {
    let py = d.py();
    let obj = d.get_item(key)?.ok_or_else(|| {
        to_pyerr(
            py,
            Error::invalid(&format!("injected.{key}"), "an array of draws", "none"),
        )
    })?;
    let a = obj.extract::<PyReadonlyArrayDyn<'_, f64>>().map_err(|e| {
        to_pyerr(
            py,
            Error::invalid(&format!("injected.{key}"), "a float64 array", e.to_string()),
        )
    })?;
    Ok(a.as_array().iter().copied().collect())
}

/// The policy of a policy mapping (the wire form of `tailwncs.policy`'s specs).
pub(crate) fn policy(py: Python<'_>, p: &Bound<'_, PyDict>) -> PyResult<Policy> {
    crate::from_py(py, p.as_any())
}

/// The whole configuration: the typed boundary (`SimConfig` deserialized from the nested
/// mapping of `tailwncs.sim.build_config`), with the injected draws beside it as arrays.
pub(crate) fn build_config(
    py: Python<'_>,
    config: &Bound<'_, PyAny>,
    injected: Option<&Bound<'_, PyDict>>,
) -> PyResult<SimConfig> {
    let mut cfg: SimConfig = crate::from_py(py, config)?;
    if let Some(inj) = injected {
        cfg.run.injected = Some(Injected {
            plant: array(inj, "plant")?,
            channel: array(inj, "channel")?,
            receiver: array(inj, "receiver")?,
            uniform: array(inj, "uniform")?,
            policy: array(inj, "policy")?,
            restarts: array(inj, "restarts")?,
        });
    }
    Ok(cfg)
}

/// Runs a simulation described by `config` (the nested mapping of `tailwncs.sim.build_config`,
/// deserialized into `tailcore::config::SimConfig`) with the GIL released; `injected` holds
/// pre-drawn numbers (`tailcore::draws::Injected`'s arrays).
#[pyfunction]
#[pyo3(signature = (config, injected = None))]
fn simulate<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    injected: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    no_panic(py, || {
        let cfg = build_config(py, config, injected)?;
        let cancel = std::sync::atomic::AtomicBool::new(false);
        let outs = crate::interruptible(py, &cancel, || sim::simulate_cancellable(&cfg, &cancel))?
            .py_err(py)?;
        let (r, m, d, n) = (outs.len(), cfg.systems.len(), cfg.d, cfg.n);
        let res = PyDict::new(py);
        let per = |f: &dyn Fn(&sim::RunOutput) -> &Vec<f64>| {
            Array2::from_shape_fn((r, m), |(i, j)| f(&outs[i])[j])
        };
        res.set_item("stability_cost", per(&|o| &o.stability).into_pyarray(py))?;
        res.set_item("control_cost", per(&|o| &o.control).into_pyarray(py))?;
        res.set_item("aoi", per(&|o| &o.aoi).into_pyarray(py))?;
        res.set_item("power", per(&|o| &o.power).into_pyarray(py))?;
        res.set_item("comm_cost", per(&|o| &o.comm).into_pyarray(py))?;
        let ints = |f: &dyn Fn(&sim::RunOutput) -> i64| Array1::from_iter(outs.iter().map(f));
        res.set_item("diverged_slot", ints(&|o| o.diverged_slot).into_pyarray(py))?;
        res.set_item(
            "diverged_system",
            ints(&|o| o.diverged_system).into_pyarray(py),
        )?;
        res.set_item(
            "z_fallbacks",
            ints(&|o| o.z_fallbacks as i64).into_pyarray(py),
        )?;
        res.set_item(
            "gain_fallbacks",
            ints(&|o| o.gain_fallbacks as i64).into_pyarray(py),
        )?;
        res.set_item(
            "transmissions",
            ints(&|o| o.transmissions as i64).into_pyarray(py),
        )?;
        res.set_item("successes", ints(&|o| o.successes as i64).into_pyarray(py))?;
        res.set_item(
            "ca_differs",
            ints(&|o| o.ca_differs as i64).into_pyarray(py),
        )?;
        let bins = tailcore::config::AGE_BINS;
        res.set_item(
            "pred_err_sq",
            Array2::from_shape_fn((r, bins), |(i, j)| outs[i].pred_err_sq[j]).into_pyarray(py),
        )?;
        res.set_item(
            "pred_err_n",
            Array2::from_shape_fn((r, bins), |(i, j)| outs[i].pred_err_n[j] as i64)
                .into_pyarray(py),
        )?;
        let ns = cfg.predictor.shadows.len();
        res.set_item(
            "shadow_err_sq",
            Array3::from_shape_fn((r, ns, bins), |(i, p, j)| {
                outs[i].shadow_err_sq[p * bins + j]
            })
            .into_pyarray(py),
        )?;
        res.set_item(
            "shadow_err_n",
            Array3::from_shape_fn((r, ns, bins), |(i, p, j)| {
                outs[i].shadow_err_n[p * bins + j] as i64
            })
            .into_pyarray(py),
        )?;
        let trajs = PyDict::new(py);
        for (i, o) in outs.iter().enumerate() {
            if let Some(t) = &o.trajectory {
                // A diverged run stops early: its trajectory has the slots actually simulated.
                let nc = cfg.channel.channels;
                let kk = t.scheduled.len() / nc;
                let tr = PyDict::new(py);
                let layout = |e: numpy::ndarray::ShapeError| {
                    to_pyerr(
                        py,
                        Error::invalid("trajectory", "whole slots", e.to_string()),
                    )
                };
                let a3 = |v: &Vec<f64>, w: usize| {
                    Array3::from_shape_vec((kk, m, w), v.clone()).map_err(layout)
                };
                let a2 = |v: &Vec<f64>| Array2::from_shape_vec((kk, m), v.clone()).map_err(layout);
                tr.set_item("x", a3(&t.x, d)?.into_pyarray(py))?;
                tr.set_item("u", a3(&t.u, n)?.into_pyarray(py))?;
                tr.set_item("x_used", a3(&t.x_used, d)?.into_pyarray(py))?;
                tr.set_item("aoi", a2(&t.aoi)?.into_pyarray(py))?;
                tr.set_item("power", a2(&t.power)?.into_pyarray(py))?;
                // One channel: (K,) as before; C channels: (K, C), the system on each channel.
                if nc == 1 {
                    tr.set_item(
                        "scheduled",
                        Array1::from(t.scheduled.clone()).into_pyarray(py),
                    )?;
                    tr.set_item("success", Array1::from(t.success.clone()).into_pyarray(py))?;
                } else {
                    let sched =
                        Array2::from_shape_vec((kk, nc), t.scheduled.clone()).map_err(layout)?;
                    let ok = Array2::from_shape_vec((kk, nc), t.success.clone()).map_err(layout)?;
                    tr.set_item("scheduled", sched.into_pyarray(py))?;
                    tr.set_item("success", ok.into_pyarray(py))?;
                }
                trajs.set_item(cfg.run.run_offset + i as u64, tr)?;
            }
        }
        res.set_item("trajectories", trajs)?;
        Ok(res)
    })
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate, m)?)
}
