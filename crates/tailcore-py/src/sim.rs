//! Binding of the whole-horizon simulator: one call per simulation, arrays in and out.

use crate::{fail_if, guarded, no_panic, to_pyerr, IntoPy};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use tailcore::arima::ArimaOrder;
use tailcore::gpr::{GprHyper, Kernel, RefitBounds};
use tailcore::policy::{Activation, Layer, Mlp, Policy, PolicyInput};
use tailcore::predictor::gpr::{GprData, GprOptions, GprTarget};
use tailcore::scheduler::learned::Scorer;
use tailcore::sim::{
    self, ArimaData, Injected, PlantKind, PredictorChoice, PredictorKind, ReceiverKind,
    SchedulerKind, SimConfig, SystemSpec, TailKind,
};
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

fn policy(py: Python<'_>, p: &Bound<'_, PyDict>) -> PyResult<Policy> {
    let kind: String = get(p, "kind")?;
    match kind.as_str() {
        "zero" => Ok(Policy::Zero),
        "linear" => {
            let (k, _) = array(p, "K")?;
            Ok(Policy::Linear { k })
        }
        "mlp" => {
            let layers = layers(py, p, "mlp")?;
            let activation = activation(py, p)?;
            let (out_scale, _) = array(p, "out_scale")?;
            let (out_offset, _) = array(p, "out_offset")?;
            let input = match p.get_item("observation")? {
                Some(o) if !o.is_none() => {
                    let name: String = o.extract()?;
                    PolicyInput::parse(&name).py_err(py)?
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
        "gaussian" => Ok(Policy::Gaussian {
            mean: array(p, "mean")?.0,
            std: array(p, "std")?.0,
        }),
        other => Err(to_pyerr(
            py,
            Error::unknown(
                "policy.kind",
                "one of 'zero', 'linear', 'mlp', 'gaussian'",
                format!("{other:?}"),
            ),
        )),
    }
}

/// A predictor named in the config (`param` names the key in errors).
fn predictor_kind(py: Python<'_>, param: &str, name: &str) -> PyResult<PredictorKind> {
    Ok(match name {
        "none" => PredictorKind::None,
        "arima" => PredictorKind::Arima,
        "gpr" => PredictorKind::Gpr,
        "kalman" => PredictorKind::Kalman,
        other => {
            return Err(to_pyerr(
                py,
                Error::unknown(
                    param,
                    "one of 'none', 'arima', 'gpr', 'kalman'",
                    format!("{other:?}"),
                ),
            ))
        }
    })
}

fn tail_kind(name: &str) -> Result<TailKind, Error> {
    match name {
        "any" => Ok(TailKind::Any),
        "position" => Ok(TailKind::Position),
        "directional" => Ok(TailKind::Directional),
        other => Err(Error::unknown(
            "tail",
            "one of 'any', 'position', 'directional'",
            format!("{other:?}"),
        )),
    }
}

pub(crate) fn gpr_kernel(name: &str) -> Result<Kernel, Error> {
    match name {
        "periodic" => Ok(Kernel::Periodic),
        "rbf" => Ok(Kernel::Rbf),
        other => Err(Error::unknown(
            "gpr_kernel",
            "one of 'periodic', 'rbf'",
            format!("{other:?}"),
        )),
    }
}

fn gpr_options(c: &Bound<'_, PyDict>) -> PyResult<GprOptions> {
    let py = c.py();
    let data = match get::<String>(c, "gpr_data")?.as_str() {
        "receptions" => GprData::Receptions,
        "series" => GprData::Series,
        other => {
            return Err(to_pyerr(
                py,
                Error::unknown(
                    "gpr_data",
                    "one of 'receptions', 'series'",
                    format!("{other:?}"),
                ),
            ))
        }
    };
    let refit = match get::<String>(c, "gpr_hyper")?.as_str() {
        "fixed" => false,
        "per-slot" => true,
        other => {
            return Err(to_pyerr(
                py,
                Error::unknown(
                    "gpr_hyper",
                    "one of 'fixed', 'per-slot'",
                    format!("{other:?}"),
                ),
            ))
        }
    };
    Ok(GprOptions {
        kernel: gpr_kernel(&get::<String>(c, "gpr_kernel")?).py_err(py)?,
        hyper: GprHyper {
            h: get(c, "gpr_h")?,
            l: get(c, "gpr_l")?,
            s: get(c, "gpr_s")?,
            noise: get(c, "gpr_noise")?,
        },
        data,
        window: get(c, "gpr_window")?,
        lag: get(c, "gpr_lag")?,
        refit,
        restarts: get(c, "gpr_restarts")?,
        bounds: RefitBounds {
            amp: get(c, "gpr_amp_bounds")?,
            l: get(c, "gpr_l_bounds")?,
        },
        target: match get::<String>(c, "gpr_target")?.as_str() {
            "state" => GprTarget::State,
            "residual" => GprTarget::Residual,
            other => {
                return Err(to_pyerr(
                    py,
                    Error::unknown(
                        "gpr_target",
                        "one of 'state', 'residual'",
                        format!("{other:?}"),
                    ),
                ))
            }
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
    let act: String = get(p, "activation")?;
    match act.as_str() {
        "tanh" => Ok(Activation::Tanh),
        "relu" => Ok(Activation::Relu),
        "identity" => Ok(Activation::Identity),
        other => Err(to_pyerr(
            py,
            Error::unknown(
                "activation",
                "one of 'tanh', 'relu', 'identity'",
                format!("{other:?}"),
            ),
        )),
    }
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
        let plant = match plant_kind[i].as_str() {
            "linear" => PlantKind::Linear,
            "mountain_car" => PlantKind::MountainCar {
                alpha: alpha[i][0],
                b: pb[i][0],
            },
            other => {
                return Err(to_pyerr(
                    py,
                    Error::unknown(
                        &format!("systems[{i}].plant"),
                        "one of 'linear', 'mountain_car'",
                        format!("{other:?}"),
                    ),
                ))
            }
        };
        systems.push(SystemSpec {
            plant,
            a: a[i].clone(),
            b: b[i].clone(),
            w: w[i].clone(),
            w_factor: wf[i].clone(),
            q: q[i].clone(),
            y: y[i].clone(),
            eta: eta[i].clone(),
            tail: tail_kind(&tails[i])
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
    let channel = crate::channel_kind(&get::<String>(c, "channel")?).py_err(py)?;
    let power = crate::power_policy(&get::<String>(c, "power")?, get(c, "p_mw")?).py_err(py)?;
    let scheduler = match get::<String>(c, "scheduler")?.as_str() {
        "round_robin" => SchedulerKind::RoundRobin,
        "control_aware" => SchedulerKind::ControlAware,
        "max_age" => SchedulerKind::MaxAge,
        "random" => SchedulerKind::Random,
        "voi" => SchedulerKind::Voi,
        "whittle" => SchedulerKind::Whittle,
        "dpp" => SchedulerKind::Dpp,
        "learned" => SchedulerKind::Learned,
        other => {
            return Err(to_pyerr(
                py,
                Error::unknown(
                    "scheduler",
                    "one of 'round_robin', 'control_aware', 'max_age', 'random', 'voi', 'whittle', 'dpp', 'learned'",
                    format!("{other:?}"),
                ),
            ))
        }
    };
    let predictor = predictor_kind(py, "predictor", &get::<String>(c, "predictor")?)?;
    let shadow_predictors = get::<Vec<String>>(c, "shadow_predictors")?
        .iter()
        .map(|name| {
            Ok(match name.as_str() {
                "gpr_residual" => PredictorChoice {
                    kind: PredictorKind::Gpr,
                    residual: true,
                },
                other => PredictorChoice {
                    kind: predictor_kind(py, "shadow_predictors", other)?,
                    residual: false,
                },
            })
        })
        .collect::<PyResult<Vec<_>>>()?;
    let arima_data = match get::<String>(c, "arima_data")?.as_str() {
        "series" => ArimaData::Series,
        "as_published" => ArimaData::AsPublished,
        other => {
            return Err(to_pyerr(
                py,
                Error::unknown(
                    "arima_data",
                    "one of 'series', 'as_published'",
                    format!("{other:?}"),
                ),
            ))
        }
    };
    let receiver = match get::<String>(c, "receiver")?.as_str() {
        "mmse" => ReceiverKind::Mmse,
        "as_published" => ReceiverKind::AsPublished,
        other => {
            return Err(to_pyerr(
                py,
                Error::unknown(
                    "receiver",
                    "one of 'mmse', 'as_published'",
                    format!("{other:?}"),
                ),
            ))
        }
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
    Ok(SimConfig {
        d,
        n,
        systems,
        policies,
        channel,
        channels: get(c, "channels")?,
        power,
        p_max_mw: get(c, "p_max_mw")?,
        n0: get(c, "n0")?,
        bandwidth: get(c, "bandwidth")?,
        gamma0: get(c, "gamma0")?,
        omega_obs: array(c, "omega")?.0,
        s_prior: array(c, "S")?.0,
        scorer: match scheduler {
            SchedulerKind::Learned => Some(scorer(py, &item(c, "scheduler_net")?)?),
            _ => None,
        },
        scheduler,
        predictor,
        gpr: gpr_options(c)?,
        arima_order: ArimaOrder {
            p: order.0,
            d: order.1,
            q: order.2,
        },
        arima_window: get(c, "arima_window")?,
        arima_data,
        receiver,
        last_system_bound: get(c, "last_system_bound")?,
        shadow_predictors,
        gain_window: get(c, "gain_window")?,
        v: get(c, "v")?,
        voi_horizon: get(c, "voi_horizon")?,
        dpp_aoi_budget: get(c, "dpp_aoi_budget")?,
        dpp_power_budget: get(c, "dpp_power_budget")?,
        psi_beta: get(c, "psi_beta")?,
        psi_p: get(c, "psi_p")?,
        zeta: get(c, "zeta")?,
        u_min: get(c, "u_min")?,
        u_max: get(c, "u_max")?,
        action_scale: get(c, "action_scale")?,
        warmup_slots: get(c, "warmup_slots")?,
        divergence_bound: get(c, "divergence_bound")?,
        horizon: get(c, "horizon")?,
        runs: get(c, "runs")?,
        run_offset: get(c, "run_offset")?,
        seed: get(c, "seed")?,
        threads: get(c, "threads")?,
        trajectory_runs: get(c, "trajectory_runs")?,
        injected,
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
        let bins = sim::AGE_BINS;
        res.set_item(
            "pred_err_sq",
            Array2::from_shape_fn((r, bins), |(i, j)| outs[i].pred_err_sq[j]).into_pyarray(py),
        )?;
        res.set_item(
            "pred_err_n",
            Array2::from_shape_fn((r, bins), |(i, j)| outs[i].pred_err_n[j] as i64)
                .into_pyarray(py),
        )?;
        let ns = cfg.shadow_predictors.len();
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
                let nc = cfg.channels;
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
                trajs.set_item(cfg.run_offset + i as u64, tr)?;
            }
        }
        res.set_item("trajectories", trajs)?;
        Ok(res)
    })
}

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
        let tail = tail_kind(tail).py_err(py)?;
        let kind = match plant {
            "linear" => PlantKind::Linear,
            "mountain_car" => PlantKind::MountainCar { alpha, b: b_freq },
            other => {
                return Err(to_pyerr(
                    py,
                    Error::unknown(
                        "plant",
                        "one of 'linear', 'mountain_car'",
                        format!("{other:?}"),
                    ),
                ))
            }
        };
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
            let env = sim::EnvBatch {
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
            sim::env_step(&env, d, n, &xf, &uf, &zf, &mut xn, &mut costs)?;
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
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(policy_actions, m)?)?;
    m.add_function(wrap_pyfunction!(policy_offline_gain, m)?)?;
    m.add_function(wrap_pyfunction!(env_step, m)?)
}
