//! Binding of the whole-horizon simulator: one call per simulation, arrays in and out.

use crate::{no_panic, to_pyerr, IntoPy};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use tailcore::arima::ArimaOrder;
use tailcore::channel::{ChannelKind, PowerKind, PowerPolicy};
use tailcore::config::{
    ArimaConfig, ArimaData, ChannelConfig, CommCost, ControlConfig, GprData, GprOptions, GprRefit,
    GprTarget, Injected, PlantKind, PlantModel, PredictorConfig, PredictorKind, ReceiverKind,
    RunConfig, SchedulerConfig, SchedulerKind, SimConfig, SystemSpec, TailKind,
};
use tailcore::gpr::{GprHyper, Kernel, RefitBounds};
use tailcore::network::{Activation, Layer, Scorer};
use tailcore::policy::{Mlp, Policy, PolicyInput, PolicyKind};
use tailcore::sim;
use tailcore::Error;

fn item<'py>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?.ok_or_else(|| {
        to_pyerr(
            d.py(),
            Error::invalid(key, "a value in the simulation config", "missing"),
        )
    })
}

fn get<'py, T: FromPyObjectOwned<'py>>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<T> {
    item(d, key)?.extract::<T>().map_err(|e| {
        let e: PyErr = e.into();
        to_pyerr(
            d.py(),
            Error::invalid(key, "a value of the right type", e.to_string()),
        )
    })
}

/// A float64 array flattened in row-major order, with its shape.
fn array(d: &Bound<'_, PyDict>, key: &str) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let a: PyReadonlyArrayDyn<'_, f64> = get(d, key)?;
    let v = a.as_array();
    Ok((v.iter().copied().collect(), v.shape().to_vec()))
}

fn per_system(d: &Bound<'_, PyDict>, key: &str, m: usize, per: usize) -> PyResult<Vec<Vec<f64>>> {
    let (v, shape) = array(d, key)?;
    if shape.first() != Some(&m) || v.len() != m * per {
        return Err(to_pyerr(
            d.py(),
            Error::invalid(
                key,
                format!("{m} systems x {per} values"),
                format!("shape {shape:?}"),
            ),
        ));
    }
    Ok(v.chunks(per).map(|c| c.to_vec()).collect())
}

pub(crate) fn policy(py: Python<'_>, p: &Bound<'_, PyDict>) -> PyResult<Policy> {
    match PolicyKind::from_name(&get::<String>(p, "kind")?).py_err(py)? {
        PolicyKind::Zero => Ok(Policy::Zero),
        PolicyKind::Linear => {
            let (k, _) = array(p, "K")?;
            Ok(Policy::Linear { k })
        }
        PolicyKind::Mlp => {
            let layers = layers(py, p, "mlp")?;
            let activation = activation(py, p)?;
            let (out_scale, _) = array(p, "out_scale")?;
            let (out_offset, _) = array(p, "out_offset")?;
            let input = match p.get_item("observation")? {
                Some(o) if !o.is_none() => {
                    let name: String = o.extract()?;
                    PolicyInput::from_name(&name).py_err(py)?
                }
                _ => PolicyInput::State,
            };
            Ok(Policy::Mlp(Mlp {
                layers,
                activation,
                squash: get(p, "squash")?,
                out_scale,
                out_offset,
                input,
            }))
        }
        PolicyKind::Gaussian => Ok(Policy::Gaussian {
            mean: array(p, "mean")?.0,
            std: array(p, "std")?.0,
        }),
    }
}

fn gpr_options(c: &Bound<'_, PyDict>) -> PyResult<GprOptions> {
    let py = c.py();
    Ok(GprOptions {
        kernel: Kernel::from_name(&get::<String>(c, "gpr_kernel")?).py_err(py)?,
        hyper: GprHyper {
            h: get(c, "gpr_h")?,
            l: get(c, "gpr_l")?,
            s: get(c, "gpr_s")?,
            noise: get(c, "gpr_noise")?,
        },
        data: GprData::from_name(&get::<String>(c, "gpr_data")?).py_err(py)?,
        window: get(c, "gpr_window")?,
        lag: get(c, "gpr_lag")?,
        refit: GprRefit::from_name(&get::<String>(c, "gpr_hyper")?).py_err(py)?
            == GprRefit::PerSlot,
        restarts: get(c, "gpr_restarts")?,
        bounds: RefitBounds {
            amp: get(c, "gpr_amp_bounds")?,
            l: get(c, "gpr_l_bounds")?,
        },
    })
}

/// MLP layers `[{"weight": (out, in), "bias": (out,)}, ...]` of a policy or scorer dict.
fn layers(py: Python<'_>, p: &Bound<'_, PyDict>, name: &str) -> PyResult<Vec<Layer>> {
    let layers_obj = item(p, "layers")?;
    let layers_list = layers_obj.cast::<PyList>().map_err(PyErr::from)?;
    let mut layers = Vec::new();
    for l in layers_list.iter() {
        let ld = l.cast::<PyDict>().map_err(PyErr::from)?;
        let (w, ws) = array(ld, "weight")?;
        let (b, _) = array(ld, "bias")?;
        if ws.len() != 2 {
            return Err(to_pyerr(
                py,
                Error::invalid(
                    &format!("{name}.layers.weight"),
                    "a 2-D (out, in) array",
                    format!("shape {ws:?}"),
                ),
            ));
        }
        layers.push(Layer::new(w, b, ws[1], ws[0]));
    }
    Ok(layers)
}

fn activation(py: Python<'_>, p: &Bound<'_, PyDict>) -> PyResult<Activation> {
    Activation::from_name(&get::<String>(p, "activation")?).py_err(py)
}

/// The `learned` scheduler's network: `{"kind": "scorer", "layers", "activation", "nobody"}`.
fn scorer(py: Python<'_>, obj: &Bound<'_, PyAny>) -> PyResult<Scorer> {
    let p = obj.cast::<PyDict>().map_err(|_| {
        to_pyerr(
            py,
            Error::invalid("scheduler_net", "a scorer dict", "another object"),
        )
    })?;
    let kind: String = get(p, "kind")?;
    if kind != "scorer" {
        return Err(to_pyerr(
            py,
            Error::unknown("scheduler_net.kind", "'scorer'", format!("{kind:?}")),
        ));
    }
    Ok(Scorer {
        layers: layers(py, p, "scheduler_net")?,
        activation: activation(py, p)?,
        nobody: get(p, "nobody")?,
    })
}

pub(crate) fn build_config(py: Python<'_>, c: &Bound<'_, PyDict>) -> PyResult<SimConfig> {
    let d: usize = get(c, "d")?;
    let n: usize = get(c, "n")?;
    let m = array(c, "A")?.1.first().copied().unwrap_or(0);
    let a = per_system(c, "A", m, d * d)?;
    let b = per_system(c, "B", m, d * n)?;
    let w = per_system(c, "W", m, d * d)?;
    let wf = per_system(c, "W_factor", m, d * d)?;
    let q = per_system(c, "Q", m, d * d)?;
    let y = per_system(c, "Y", m, n * n)?;
    let eta = per_system(c, "eta", m, d)?;
    let x0 = per_system(c, "x0", m, d)?;
    let plant_kind: Vec<String> = get(c, "plant")?;
    let alpha = per_system(c, "plant_alpha", m, 1)?;
    let pb = per_system(c, "plant_b", m, 1)?;
    let pidx: Vec<usize> = get(c, "policy_index")?;
    let tails: Vec<String> = get(c, "tail")?;
    if plant_kind.len() != m || pidx.len() != m || tails.len() != m {
        return Err(to_pyerr(
            py,
            Error::invalid(
                "plant/policy_index/tail",
                format!("{m} entries"),
                format!("{} / {} / {}", plant_kind.len(), pidx.len(), tails.len()),
            ),
        ));
    }
    let mut systems = Vec::with_capacity(m);
    for i in 0..m {
        let model = PlantModel::from_name(&plant_kind[i])
            .map_err(|e| to_pyerr(py, e.map_param(|p| format!("systems[{i}].{p}"))))?;
        systems.push(SystemSpec {
            plant: PlantKind::new(model, alpha[i][0], pb[i][0]),
            a: a[i].clone(),
            b: b[i].clone(),
            w: w[i].clone(),
            w_factor: wf[i].clone(),
            q: q[i].clone(),
            y: y[i].clone(),
            eta: eta[i].clone(),
            tail: TailKind::from_name(&tails[i])
                .map_err(|e| to_pyerr(py, e.map_param(|p| format!("systems[{i}].{p}"))))?,
            x0: x0[i].clone(),
            policy: pidx[i],
        });
    }
    let pol_obj = item(c, "policies")?;
    let pol_list = pol_obj.cast::<PyList>().map_err(PyErr::from)?;
    let mut policies = Vec::new();
    for p in pol_list.iter() {
        policies.push(policy(py, p.cast::<PyDict>().map_err(PyErr::from)?)?);
    }
    let scheduler = SchedulerKind::from_user_name(&get::<String>(c, "scheduler")?).py_err(py)?;
    let shadows = get::<Vec<String>>(c, "shadow_predictors")?
        .iter()
        .map(|name| {
            PredictorKind::from_name(name)
                .map_err(|e| to_pyerr(py, e.map_param(|_| "shadow_predictors".into())))
        })
        .collect::<PyResult<Vec<_>>>()?;
    // The residual GP is the GP predictor with gpr_target = 'residual' (Scenario.gpr_target).
    let predictor = match PredictorKind::from_name(&get::<String>(c, "predictor")?).py_err(py)? {
        PredictorKind::Gpr
            if GprTarget::from_name(&get::<String>(c, "gpr_target")?).py_err(py)?
                == GprTarget::Residual =>
        {
            PredictorKind::GprResidual
        }
        other => other,
    };
    let order: (usize, usize, usize) = get(c, "arima_order")?;
    let injected = match c.get_item("injected")? {
        Some(obj) if !obj.is_none() => {
            let inj = obj.cast::<PyDict>().map_err(PyErr::from)?;
            Some(Injected {
                plant: array(inj, "plant")?.0,
                channel: array(inj, "channel")?.0,
                receiver: array(inj, "receiver")?.0,
                uniform: array(inj, "uniform")?.0,
                policy: array(inj, "policy")?.0,
                restarts: array(inj, "restarts")?.0,
            })
        }
        _ => None,
    };
    let power = PowerKind::from_name(&get::<String>(c, "power")?).py_err(py)?;
    Ok(SimConfig {
        d,
        n,
        systems,
        channel: ChannelConfig {
            kind: ChannelKind::from_name(&get::<String>(c, "channel")?).py_err(py)?,
            channels: get(c, "channels")?,
            power: PowerPolicy::new(power, get(c, "p_mw")?),
            p_max_mw: get(c, "p_max_mw")?,
            n0: get(c, "n0")?,
            bandwidth: get(c, "bandwidth")?,
            gamma0: get(c, "gamma0")?,
            omega_obs: array(c, "omega")?.0,
            s_prior: array(c, "S")?.0,
            receiver: ReceiverKind::from_name(&get::<String>(c, "receiver")?).py_err(py)?,
        },
        scheduler: SchedulerConfig {
            kind: scheduler,
            scorer: match scheduler {
                SchedulerKind::Learned => Some(scorer(py, &item(c, "scheduler_net")?)?),
                _ => None,
            },
            v: get(c, "v")?,
            zeta: get(c, "zeta")?,
            voi_horizon: get(c, "voi_horizon")?,
            dpp_aoi_budget: get(c, "dpp_aoi_budget")?,
            dpp_power_budget: get(c, "dpp_power_budget")?,
            last_system_bound: get(c, "last_system_bound")?,
        },
        predictor: PredictorConfig {
            kind: predictor,
            gpr: gpr_options(c)?,
            arima: ArimaConfig {
                order: ArimaOrder {
                    p: order.0,
                    d: order.1,
                    q: order.2,
                },
                window: get(c, "arima_window")?,
                data: ArimaData::from_name(&get::<String>(c, "arima_data")?).py_err(py)?,
            },
            shadows,
        },
        control: ControlConfig {
            policies,
            u_min: get(c, "u_min")?,
            u_max: get(c, "u_max")?,
            action_scale: get(c, "action_scale")?,
            gain_window: get(c, "gain_window")?,
        },
        comm: CommCost {
            psi_beta: get(c, "psi_beta")?,
            psi_p: get(c, "psi_p")?,
        },
        run: RunConfig {
            horizon: get(c, "horizon")?,
            runs: get(c, "runs")?,
            run_offset: get(c, "run_offset")?,
            seed: get(c, "seed")?,
            threads: get(c, "threads")?,
            warmup_slots: get(c, "warmup_slots")?,
            divergence_bound: get(c, "divergence_bound")?,
            trajectory_runs: get(c, "trajectory_runs")?,
            injected,
        },
    })
}

/// Runs a simulation described by `config` (see `tailwncs.sim` for the keys) with the GIL released.
#[pyfunction]
fn simulate<'py>(py: Python<'py>, config: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyDict>> {
    no_panic(py, || {
        let cfg = build_config(py, config)?;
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
