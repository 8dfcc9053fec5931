//! The plants' dynamics (eq. 1, the mountain car of Section V, the cart-pole and the pendulum)
//! and a batch of independent plants stepped at once (the RL control environment's step).
//!
//! The cart-pole and the pendulum are continuous-time models stepped by one explicit Euler step
//! of the slot length per slot (gymnasium's `CartPole-v1` default, `kinematics_integrator =
//! "euler"`: positions advance with the velocities at the start of the slot), and the plant
//! noise is added to the state after the step, x' = f(x, u) + w: w is the per-slot error of the
//! model, so G = df/dw = I for the EKF. Their `A`, `B` (what controllers, predictors and bounds
//! use) default to the exact Jacobians of that discrete step at the upright equilibrium
//! (`CartPole::linearization`, `Pendulum::linearization`).

use crate::config::{CartPole, Pendulum, PlantKind, TailKind};
use crate::cost::stage_cost;
use crate::error::{check_finite, Error, Result};
use nalgebra::{SMatrix, SVector};

fn mat<const R: usize, const C: usize>(v: &[f64]) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_row_slice(v)
}

fn invalid(param: &str, expected: impl Into<String>, got: impl Into<String>) -> Error {
    Error::invalid(param, expected, got)
}

/// One plant transition, eq. (1) for `Linear`; the mountain car of Section V (x = [delta, v],
/// D = 2, N = 1): v' = v + u + alpha sin(b delta) + w_2, delta' = delta + v' + w_1; the cart-pole
/// and the pendulum: one explicit Euler step of their dynamics, plus w.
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
        // A validated config has D = 4 (cart-pole) / D = 2 (pendulum) and N = 1: other shapes
        // never reach here, and return x unchanged rather than index out of bounds.
        PlantKind::CartPole(c) => {
            let mut xn = *x;
            if D == 4 {
                let f = c.step(&[x[0], x[1], x[2], x[3]], u[0]);
                for i in 0..4 {
                    xn[i] = f[i] + w[i];
                }
            }
            xn
        }
        PlantKind::Pendulum(p) => {
            let mut xn = *x;
            if D == 2 {
                let f = p.step(&[x[0], x[1]], u[0]);
                xn[0] = f[0] + w[0];
                xn[1] = f[1] + w[1];
            }
            xn
        }
    }
}

/// The cart-pole's accelerations and their partial derivatives at one state.
struct CartPoleAcc {
    xacc: f64,
    thetaacc: f64,
    /// d xacc / d theta, d xacc / d theta_dot, d thetaacc / d theta, d thetaacc / d theta_dot.
    dx_dtheta: f64,
    dx_domega: f64,
    dth_dtheta: f64,
    dth_domega: f64,
}

impl CartPole {
    /// Gymnasium's `CartPoleEnv.step` accelerations (Florian 2007, eq. 21-22 with no friction),
    /// in its order of operations, for pole angle theta, angular velocity omega and force u:
    /// temp = (u + m_p l omega^2 sin) / M, thetaacc = (g sin - cos temp) / (l (4/3 - m_p cos^2 / M)),
    /// xacc = temp - m_p l thetaacc cos / M, with M = m_c + m_p.
    #[inline]
    fn accelerations(&self, theta: f64, omega: f64, u: f64, derivatives: bool) -> CartPoleAcc {
        let (sin, cos) = theta.sin_cos();
        let total = self.masspole + self.masscart;
        let ml = self.masspole * self.length;
        let temp = (u + ml * (omega * omega) * sin) / total;
        let den = self.length * (4.0 / 3.0 - self.masspole * (cos * cos) / total);
        let thetaacc = (self.gravity * sin - cos * temp) / den;
        let xacc = temp - ml * thetaacc * cos / total;
        let mut acc = CartPoleAcc {
            xacc,
            thetaacc,
            dx_dtheta: 0.0,
            dx_domega: 0.0,
            dth_dtheta: 0.0,
            dth_domega: 0.0,
        };
        if derivatives {
            let dtemp_dtheta = ml * (omega * omega) * cos / total;
            let dtemp_domega = 2.0 * ml * omega * sin / total;
            let dden_dtheta = self.length * 2.0 * self.masspole * cos * sin / total;
            let dnum_dtheta = self.gravity * cos + sin * temp - cos * dtemp_dtheta;
            acc.dth_dtheta = (dnum_dtheta - thetaacc * dden_dtheta) / den;
            acc.dth_domega = -cos * dtemp_domega / den;
            acc.dx_dtheta = dtemp_dtheta - ml / total * (acc.dth_dtheta * cos - thetaacc * sin);
            acc.dx_domega = dtemp_domega - ml / total * cos * acc.dth_domega;
        }
        acc
    }

    /// One explicit Euler step of `dt` without noise (gymnasium's `kinematics_integrator =
    /// "euler"`): x' = x + dt [x_dot, xacc, theta_dot, thetaacc] at the start of the slot.
    #[inline]
    pub fn step(&self, x: &[f64; 4], u: f64) -> [f64; 4] {
        let acc = self.accelerations(x[2], x[3], u, false);
        let t = self.dt;
        [
            x[0] + t * x[1],
            x[1] + t * acc.xacc,
            x[2] + t * x[3],
            x[3] + t * acc.thetaacc,
        ]
    }

    /// The step and its Jacobian F = df/dx at x (row-major): I + dt J, where J's rows are
    /// [0, 1, 0, 0], [0, 0, dxacc/dtheta, dxacc/domega], [0, 0, 0, 1],
    /// [0, 0, dthetaacc/dtheta, dthetaacc/domega] (the accelerations do not depend on the cart's
    /// position or velocity).
    #[inline]
    pub fn step_with_jacobian(&self, x: &[f64; 4], u: f64) -> ([f64; 4], [[f64; 4]; 4]) {
        let acc = self.accelerations(x[2], x[3], u, true);
        let t = self.dt;
        let next = [
            x[0] + t * x[1],
            x[1] + t * acc.xacc,
            x[2] + t * x[3],
            x[3] + t * acc.thetaacc,
        ];
        let f = [
            [1.0, t, 0.0, 0.0],
            [0.0, 1.0, t * acc.dx_dtheta, t * acc.dx_domega],
            [0.0, 0.0, 1.0, t],
            [0.0, 0.0, t * acc.dth_dtheta, 1.0 + t * acc.dth_domega],
        ];
        (next, f)
    }

    /// (A, B) of the step at the upright, x = 0, u = 0 (row-major, B a column): with M = m_c + m_p
    /// and h = 4/3 - m_p / M, dthetaacc/dtheta = g / (l h), dthetaacc/du = -1 / (M l h),
    /// dxacc/dtheta = -m_p g / (M h), dxacc/du = (1 + m_p / (M h)) / M and the omega-derivatives
    /// vanish (they carry omega), so A = I + dt J(0) and B = dt [0, dxacc/du, 0, dthetaacc/du].
    pub fn linearization(&self) -> ([[f64; 4]; 4], [f64; 4]) {
        let total = self.masspole + self.masscart;
        let h = 4.0 / 3.0 - self.masspole / total;
        let t = self.dt;
        let a = [
            [1.0, t, 0.0, 0.0],
            [
                0.0,
                1.0,
                -t * self.masspole * self.gravity / (total * h),
                0.0,
            ],
            [0.0, 0.0, 1.0, t],
            [0.0, 0.0, t * self.gravity / (self.length * h), 1.0],
        ];
        let b = [
            0.0,
            t * (1.0 + self.masspole / (total * h)) / total,
            0.0,
            -t / (total * self.length * h),
        ];
        (a, b)
    }
}

impl Pendulum {
    /// theta'' = (g / l) sin(theta) - damping theta' + u / (m l^2), theta from upright.
    #[inline]
    fn acceleration(&self, theta: f64, omega: f64, u: f64) -> f64 {
        (self.gravity / self.length) * theta.sin() - self.damping * omega
            + u / (self.mass * self.length * self.length)
    }

    /// One explicit Euler step of `dt` without noise: theta' = theta + dt omega,
    /// omega' = omega + dt theta''(theta, omega, u).
    #[inline]
    pub fn step(&self, x: &[f64; 2], u: f64) -> [f64; 2] {
        let t = self.dt;
        [x[0] + t * x[1], x[1] + t * self.acceleration(x[0], x[1], u)]
    }

    /// The step and F = [[1, dt], [dt (g / l) cos(theta), 1 - dt damping]].
    #[inline]
    pub fn step_with_jacobian(&self, x: &[f64; 2], u: f64) -> ([f64; 2], [[f64; 2]; 2]) {
        let t = self.dt;
        let f = [
            [1.0, t],
            [
                t * (self.gravity / self.length) * x[0].cos(),
                1.0 - t * self.damping,
            ],
        ];
        (self.step(x, u), f)
    }

    /// (A, B) at the upright: A = [[1, dt], [dt g / l, 1 - dt damping]], B = [0, dt / (m l^2)].
    pub fn linearization(&self) -> ([[f64; 2]; 2], [f64; 2]) {
        let t = self.dt;
        (
            [
                [1.0, t],
                [t * self.gravity / self.length, 1.0 - t * self.damping],
            ],
            [0.0, t / (self.mass * self.length * self.length)],
        )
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
    if let Some((pd, pn)) = env.plant.dims() {
        if (d, n) != (pd, pn) {
            return Err(invalid(
                "plant",
                format!("D = {pd}, N = {pn} for {}", env.plant.label()),
                format!("D = {d}, N = {n}"),
            ));
        }
    }
    env.plant.validate_params("")?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, SVector, Vector1, Vector2, Vector4};

    fn cart_pole_ab(c: &CartPole) -> (Matrix4<f64>, SMatrix<f64, 4, 1>) {
        let (a, b) = c.linearization();
        (
            Matrix4::from_fn(|i, j| a[i][j]),
            SMatrix::<f64, 4, 1>::from_column_slice(&b),
        )
    }

    /// Central differences of `f` in x (columns 0..D) and in u (column D), step h.
    fn numeric_jacobian<const D: usize>(
        f: impl Fn(&SVector<f64, D>, f64) -> SVector<f64, D>,
        x: &SVector<f64, D>,
        u: f64,
        h: f64,
    ) -> (SMatrix<f64, D, D>, SVector<f64, D>) {
        let mut fx = SMatrix::<f64, D, D>::zeros();
        for j in 0..D {
            let mut e = SVector::<f64, D>::zeros();
            e[j] = h;
            fx.set_column(j, &((f(&(x + e), u) - f(&(x - e), u)) / (2.0 * h)));
        }
        let fu = (f(x, u + h) - f(x, u - h)) / (2.0 * h);
        (fx, fu)
    }

    /// The written-out (A, B) are the step's Jacobians at the upright, by central differences
    /// (error ~ h^2 times the third derivatives, ~1e-10 here), for the defaults and other
    /// parameters; and `step_with_jacobian`'s F matches away from the upright.
    #[test]
    fn cart_pole_linearization_and_jacobian_match_finite_differences() {
        let other = CartPole {
            gravity: 3.7,
            masscart: 2.5,
            masspole: 0.7,
            length: 1.3,
            dt: 0.01,
        };
        for c in [CartPole::default(), other] {
            let step =
                |x: &Vector4<f64>, u: f64| Vector4::from(c.step(&[x[0], x[1], x[2], x[3]], u));
            let (a, b) = cart_pole_ab(&c);
            let (fx, fu) = numeric_jacobian(step, &Vector4::zeros(), 0.0, 1e-5);
            assert!((fx - a).abs().max() < 1e-9, "{fx} vs {a}");
            assert!((fu - b).abs().max() < 1e-9, "{fu} vs {b}");
            for x in [
                Vector4::new(0.3, -0.2, 0.4, 1.1),
                Vector4::new(-1.0, 0.5, -2.5, -3.0),
                Vector4::new(0.0, 0.0, 3.0, 0.2),
            ] {
                let (next, f) = c.step_with_jacobian(&[x[0], x[1], x[2], x[3]], 0.8);
                assert_eq!(next, c.step(&[x[0], x[1], x[2], x[3]], 0.8));
                let (fx, _) = numeric_jacobian(step, &x, 0.8, 1e-5);
                let f = Matrix4::from_fn(|i, j| f[i][j]);
                assert!((fx - f).abs().max() < 1e-8, "at {x}: {fx} vs {f}");
            }
        }
    }

    /// Gymnasium's numbers for the default cart-pole: thetaacc = 15.76 theta - 1.46 u per second
    /// squared near the upright (the textbook linearization of CartPole-v1).
    #[test]
    fn cart_pole_default_linearization_has_gymnasiums_constants() {
        let c = CartPole::default();
        let (a, b) = c.linearization();
        assert!((a[3][2] / c.dt - 15.776).abs() < 1e-3, "{}", a[3][2] / c.dt);
        assert!((b[3] / c.dt + 1.4634).abs() < 1e-4, "{}", b[3] / c.dt);
        assert!((b[1] / c.dt - 0.9756).abs() < 1e-4, "{}", b[1] / c.dt);
    }

    #[test]
    fn pendulum_linearization_and_jacobian_match_finite_differences() {
        let other = Pendulum {
            gravity: 9.81,
            mass: 0.3,
            length: 0.4,
            damping: 0.6,
            dt: 0.01,
        };
        for p in [Pendulum::default(), other] {
            let step = |x: &Vector2<f64>, u: f64| Vector2::from(p.step(&[x[0], x[1]], u));
            let (a, b) = p.linearization();
            let (fx, fu) = numeric_jacobian(step, &Vector2::zeros(), 0.0, 1e-5);
            let a = nalgebra::Matrix2::from_fn(|i, j| a[i][j]);
            assert!((fx - a).abs().max() < 1e-9, "{fx} vs {a}");
            assert!((fu - Vector2::from(b)).abs().max() < 1e-9, "{fu}");
            for x in [Vector2::new(0.7, -1.2), Vector2::new(-2.9, 4.0)] {
                let (_, f) = p.step_with_jacobian(&[x[0], x[1]], -0.4);
                let (fx, _) = numeric_jacobian(step, &x, -0.4, 1e-5);
                let f = nalgebra::Matrix2::from_fn(|i, j| f[i][j]);
                assert!((fx - f).abs().max() < 1e-8, "at {x}: {fx} vs {f}");
            }
        }
    }

    /// Near the upright the nonlinear step leaves its linearization by O(|x|^2), in fact by
    /// O(|x|^3): both maps are odd in (x, u) (the mirror image of a motion is a motion), so
    /// their Taylor series have no quadratic terms, and halving (x, u) divides the gap by 8 (to
    /// within the quintic terms).
    #[test]
    fn the_step_leaves_its_linearization_at_third_order() {
        let c = CartPole::default();
        let (a, b) = cart_pole_ab(&c);
        let dir = Vector4::new(0.5, -0.3, 1.0, 0.8);
        let gap = |eps: f64| {
            let x = dir * eps;
            let u = 2.0 * eps;
            let lin = a * x + b * Vector1::new(u);
            (Vector4::from(c.step(&[x[0], x[1], x[2], x[3]], u)) - lin).norm()
        };
        let (g1, g2) = (gap(0.02), gap(0.01));
        assert!(g1 > 0.0 && g1 < 0.02f64.powi(2), "{g1}");
        assert!((g1 / g2 - 8.0).abs() < 0.2, "{g1} {g2}");
        let p = Pendulum {
            damping: 0.3,
            ..Pendulum::default()
        };
        let (pa, pb) = p.linearization();
        let pgap = |eps: f64| {
            let x = [eps, -0.5 * eps];
            let f = p.step(&x, eps);
            let lin0 = pa[0][0] * x[0] + pa[0][1] * x[1] + pb[0] * eps;
            let lin1 = pa[1][0] * x[0] + pa[1][1] * x[1] + pb[1] * eps;
            ((f[0] - lin0).powi(2) + (f[1] - lin1).powi(2)).sqrt()
        };
        let (p1, p2) = (pgap(0.02), pgap(0.01));
        assert!(p1 > 0.0 && p1 < 0.02f64.powi(2), "{p1}");
        assert!((p1 / p2 - 8.0).abs() < 0.2, "{p1} {p2}");
    }

    /// `step_plant` adds w after the Euler step, and a shape the plant is not validated for
    /// never indexes out of bounds.
    #[test]
    fn step_plant_adds_the_noise_after_the_step() {
        let c = CartPole::default();
        let plant = PlantKind::CartPole(c);
        let (a, b) = cart_pole_ab(&c);
        let x = Vector4::new(0.1, 0.2, -0.3, 0.4);
        let w = Vector4::new(1e-3, -2e-3, 3e-3, -4e-3);
        let got = step_plant(plant, &a, &b, &x, &Vector1::new(1.5), &w);
        let want = Vector4::from(c.step(&[0.1, 0.2, -0.3, 0.4], 1.5)) + w;
        assert_eq!(got, want);
        let x2 = Vector2::new(0.3, 0.1);
        let a2 = nalgebra::Matrix2::identity();
        let b2 = SMatrix::<f64, 2, 1>::zeros();
        assert_eq!(
            step_plant(plant, &a2, &b2, &x2, &Vector1::new(1.0), &x2),
            x2
        );
    }

    /// The environment batch refuses a plant at the wrong shape and bad parameters, by name.
    #[test]
    fn env_step_names_bad_plants() {
        let i2 = [1.0, 0.0, 0.0, 1.0];
        let eta = [0.1, 0.1];
        let run = |plant: PlantKind| {
            let env = EnvBatch {
                plant,
                a: &i2,
                b: &[0.0, 1.0],
                w_factor: &i2,
                q: &i2,
                y: &[1.0],
                eta: &eta,
                tail: TailKind::Any,
                u_min: -1.0,
                u_max: 1.0,
            };
            let (mut xn, mut costs) = ([0.0; 2], [0.0; 2]);
            env_step(
                &env,
                2,
                1,
                &[0.0; 2],
                &[0.0],
                &[0.0; 2],
                &mut xn,
                &mut costs,
            )
            .map_err(|e| e.to_string())
        };
        let e = run(PlantKind::CartPole(CartPole::default())).unwrap_err();
        assert!(
            e.contains("`plant`") && e.contains("D = 4, N = 1 for the cart-pole"),
            "{e}"
        );
        let e = run(PlantKind::Pendulum(Pendulum {
            length: 0.0,
            ..Pendulum::default()
        }))
        .unwrap_err();
        assert!(e.contains("`length`") && e.contains("> 0"), "{e}");
        run(PlantKind::Pendulum(Pendulum::default())).unwrap();
    }
}
