//! The plants' dynamics (eq. 1 and the mountain car of Section V) and a batch of independent
//! plants stepped at once (the RL control environment's step).

use crate::config::{PlantKind, TailKind};
use crate::cost::stage_cost;
use crate::error::{check_finite, Error, Result};
use nalgebra::{SMatrix, SVector};

fn mat<const R: usize, const C: usize>(v: &[f64]) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_row_slice(v)
}

fn invalid(param: &str, expected: impl Into<String>, got: impl Into<String>) -> Error {
    Error::invalid(param, expected, got)
}

/// One plant transition, eq. (1) for `Linear`; the mountain car of Section V otherwise
/// (x = [delta, v], D = 2, N = 1): v' = v + u + alpha sin(b delta) + w_2, delta' = delta + v' + w_1.
#[inline]
pub fn step_plant<const D: usize, const N: usize>(
    plant: PlantKind,
    a: &SMatrix<f64, D, D>,
    b: &SMatrix<f64, D, N>,
    x: &SVector<f64, D>,
    u: &SVector<f64, N>,
    w: &SVector<f64, D>,
) -> SVector<f64, D> {
    match plant {
        PlantKind::Linear => a * x + b * u + w,
        PlantKind::MountainCar { alpha, b: freq } => {
            let mut xn = *x;
            if D == 2 {
                let v_next = x[1] + u[0] + alpha * (freq * x[0]).sin() + w[1];
                xn[0] = x[0] + v_next + w[0];
                xn[1] = v_next;
            }
            xn
        }
    }
}

/// A batch of independent environments stepped at once (the RL vector env): clips each action to
/// [u_min, u_max], returns the stage costs at (x, u) and writes the next states.
pub struct EnvBatch<'a> {
    pub plant: PlantKind,
    pub a: &'a [f64],
    pub b: &'a [f64],
    pub w_factor: &'a [f64],
    pub q: &'a [f64],
    pub y: &'a [f64],
    pub eta: &'a [f64],
    pub tail: TailKind,
    pub u_min: f64,
    pub u_max: f64,
}

/// Steps every environment of `x` (E x D, row-major) with actions `u` (E x N) and standard normal
/// draws `z` (E x D); writes `x_next` and the stage costs (stability, control) per environment.
#[allow(clippy::too_many_arguments)]
pub fn env_step(
    env: &EnvBatch<'_>,
    d: usize,
    n: usize,
    x: &[f64],
    u: &[f64],
    z: &[f64],
    x_next: &mut [f64],
    costs: &mut [f64],
) -> Result<()> {
    let e = x.len() / d.max(1);
    for (name, got, want) in [
        ("x", x.len(), e * d),
        ("u", u.len(), e * n),
        ("z", z.len(), e * d),
        ("A", env.a.len(), d * d),
        ("B", env.b.len(), d * n),
        ("W_factor", env.w_factor.len(), d * d),
        ("Q", env.q.len(), d * d),
        ("Y", env.y.len(), n * n),
        ("eta", env.eta.len(), d),
        ("x_next", x_next.len(), e * d),
        ("costs", costs.len(), 2 * e),
    ] {
        if got != want {
            return Err(invalid(name, format!("{want} values"), format!("{got}")));
        }
    }
    if matches!(env.plant, PlantKind::MountainCar { .. }) && (d, n) != (2, 1) {
        return Err(invalid(
            "plant",
            "D = 2, N = 1 for the mountain car",
            format!("D = {d}, N = {n}"),
        ));
    }
    if env.tail == TailKind::Directional && d != 2 {
        return Err(invalid(
            "tail",
            "D = 2 (position, velocity) for the directional tail indicator",
            format!("D = {d}"),
        ));
    }
    check_finite("u", u.iter())?;
    crate::dispatch_dims!(
        (d, n),
        env_step_fixed,
        Err(invalid(
            "state/action dimension",
            "1 <= D <= 4 and 1 <= N <= 2",
            format!("D = {d}, N = {n}")
        )),
        env,
        x,
        u,
        z,
        x_next,
        costs
    )
}

fn env_step_fixed<const D: usize, const N: usize>(
    env: &EnvBatch<'_>,
    x: &[f64],
    u: &[f64],
    z: &[f64],
    x_next: &mut [f64],
    costs: &mut [f64],
) -> Result<()> {
    let a = mat::<D, D>(env.a);
    let b = mat::<D, N>(env.b);
    let l = mat::<D, D>(env.w_factor);
    let q = mat::<D, D>(env.q);
    let y = mat::<N, N>(env.y);
    for i in 0..x.len() / D {
        let xi = SVector::<f64, D>::from_column_slice(&x[i * D..(i + 1) * D]);
        let ui = SVector::<f64, N>::from_column_slice(&u[i * N..(i + 1) * N])
            .map(|v| v.max(env.u_min).min(env.u_max));
        let w = l * SVector::<f64, D>::from_column_slice(&z[i * D..(i + 1) * D]);
        let (stab, ctrl) = stage_cost(&xi, &ui, &q, &y, env.eta, env.tail);
        costs[2 * i] = stab;
        costs[2 * i + 1] = ctrl;
        x_next[i * D..(i + 1) * D]
            .copy_from_slice(step_plant(env.plant, &a, &b, &xi, &ui, &w).as_slice());
    }
    Ok(())
}
