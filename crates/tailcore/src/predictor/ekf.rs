//! Extended-Kalman open-loop predictor (issue 29): rolls the plant's own noise-free map forward
//! with the applied actions from the last reception, x_hat' = f(x_hat, u), and propagates the
//! covariance with the map's Jacobians at the point each step starts from,
//! P' = F P F^T + G W G^T (F = df/dx, G = df/dw). It restarts from (x_tilde, V) at a reception
//! without fusing the prior, and P_0 = 0 since x_0 is known, as `kalman` does.
//!
//! - Linear plant (eq. 1): f(x, u) = A x + B u, F = A, G = I: `kalman`'s step itself
//!   (`kalman::linear_step`), so the two agree bit for bit.
//! - Mountain car (Section V, deviation coordinates x = [delta, v]):
//!   v' = v + u + alpha sin(b delta) + w_2, delta' = delta + v' + w_1 (`plant::step_plant`; here
//!   with w = 0 and one branch-free sin/cos of b delta for the map and its Jacobian), so with
//!   c = alpha b cos(b delta),
//!   F = [[1 + c, 1], [c, 1]] (at delta = 0 the system's A, the linearization `kalman` rolls),
//!   G = [[1, 1], [0, 1]] (w_2 enters delta' through v').
//! - Cart-pole and pendulum (plant.rs): one explicit Euler step of their dynamics, with w added
//!   after it, so G = I; F is the step's exact Jacobian (`CartPole::step_with_jacobian`,
//!   `Pendulum::step_with_jacobian`), at the upright the system's default A. The map and F come
//!   from the same function the plant steps with, so the mean is the plant's map bit for bit.
//!
//! Why Jacobians rather than an unscented transform (docs/model.md, the predictor's entry): the
//! map's only nonlinearity is one sine of one coordinate, smooth on the scale of the covariance
//! (b^2 P_delta is small after a reception), so a first-order covariance is accurate where the
//! covariance is small; an unscented transform costs 2D + 1 = 5 evaluations of the map per step,
//! against the 2x `kalman` budget, and on a linear plant it would not be `kalman` bit for bit.

use super::kalman::linear_step;
use super::{Context, Model, Observation, Predict, PredictionOut};
use crate::config::{PlantKind, SimConfig};
use crate::fastmath::sin_cos_turns;
use nalgebra::{SMatrix, SVector};

/// 1 / (2 pi): the angle b delta in turns.
const FRAC_1_TAU: f64 = 0.5 / std::f64::consts::PI;

pub struct EkfPredictor<const D: usize> {
    x: SVector<f64, D>,
    p: SMatrix<f64, D, D>,
}

impl<const D: usize> EkfPredictor<D> {
    pub fn new(x0: SVector<f64, D>) -> Self {
        EkfPredictor {
            x: x0,
            p: SMatrix::zeros(),
        }
    }
}

/// One step of the plant's noise-free map from (x, P) with action u, and the covariance
/// F P F^T + G W G^T with the Jacobians at x (see the module documentation).
#[inline]
pub fn ekf_step<const D: usize, const N: usize>(
    model: &Model<'_, D, N>,
    x: &SVector<f64, D>,
    p: &SMatrix<f64, D, D>,
    u: &SVector<f64, N>,
) -> (SVector<f64, D>, SMatrix<f64, D, D>) {
    match model.plant {
        PlantKind::Linear => linear_step(model, x, p, u),
        // A validated config has D = 2, N = 1 for the mountain car.
        PlantKind::MountainCar { alpha, b } if D == 2 => {
            // sin and cos of one angle in one branch-free evaluation: two libm calls would cost
            // the predictor 3x `kalman` per slot (benches/README.md). Within ~1e-16 max(1, |b
            // delta|) of libm's (the angle's rounding to turns), i.e. the plant's map
            // (`plant::step_plant`, w = 0) to round-off.
            let (sin, cos) = sin_cos_turns(b * x[0] * FRAC_1_TAU);
            let mut xn = *x;
            xn[1] = x[1] + u[0] + alpha * sin;
            xn[0] = x[0] + xn[1];
            let c = alpha * b * cos;
            let mut f = SMatrix::<f64, D, D>::identity();
            f[(0, 0)] = 1.0 + c;
            f[(0, 1)] = 1.0;
            f[(1, 0)] = c;
            // G W G^T with G = [[1, 1], [0, 1]], written out (4 additions, not two products).
            let w = model.w;
            let mut gwg = *w;
            gwg[(0, 0)] = (w[(0, 0)] + w[(1, 0)]) + (w[(0, 1)] + w[(1, 1)]);
            gwg[(0, 1)] = w[(0, 1)] + w[(1, 1)];
            gwg[(1, 0)] = w[(1, 0)] + w[(1, 1)];
            (xn, f * p * f.transpose() + gwg)
        }
        // Cart-pole and pendulum: x' = f(x, u) + w, so G = I and the noise term is W itself.
        PlantKind::CartPole(c) if D == 4 => {
            let (xn, f) = c.step_with_jacobian(&[x[0], x[1], x[2], x[3]], u[0]);
            let f = SMatrix::<f64, D, D>::from_fn(|i, j| f[i][j]);
            (SVector::<f64, D>::from_fn(|i, _| xn[i]), f * p * f.transpose() + model.w)
        }
        PlantKind::Pendulum(q) if D == 2 => {
            let (xn, f) = q.step_with_jacobian(&[x[0], x[1]], u[0]);
            let f = SMatrix::<f64, D, D>::from_fn(|i, j| f[i][j]);
            (SVector::<f64, D>::from_fn(|i, _| xn[i]), f * p * f.transpose() + model.w)
        }
        PlantKind::MountainCar { .. } | PlantKind::CartPole(_) | PlantKind::Pendulum(_) => {
            unreachable!("a nonlinear plant is validated to its D (SystemSpec::validate)")
        }
    }
}

impl<const D: usize, const N: usize> Predict<D, N> for EkfPredictor<D> {
    fn from_config(_cfg: &SimConfig, x0: SVector<f64, D>) -> Self {
        EkfPredictor::new(x0)
    }

    fn predict(&mut self, _k: usize, _ctx: &mut Context<'_, '_, D, N>) -> PredictionOut<D> {
        (self.x, self.p)
    }

    fn observe(&mut self, obs: &Observation<D, N>, model: &Model<'_, D, N>) {
        let (base, p) = match obs.fresh {
            Some((xt, v)) => (xt, v),
            None => (self.x, obs.psi),
        };
        (self.x, self.p) = ekf_step(model, &base, &p, &obs.u);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::step_plant;
    use nalgebra::{Matrix2, Matrix2x1, Vector1, Vector2};

    const ALPHA: f64 = 0.0025;
    const B: f64 = 3.0;

    fn car() -> (Matrix2<f64>, Matrix2x1<f64>, Matrix2<f64>) {
        let ab = ALPHA * B;
        (
            Matrix2::new(1.0 + ab, 1.0, ab, 1.0),
            Matrix2x1::new(1.0, 1.0),
            Matrix2::new(0.02, 0.0, 0.0, 0.02),
        )
    }

    /// The Jacobians against central differences of the plant's own map, in x and in w.
    #[test]
    fn jacobians_match_finite_differences_of_the_plant() {
        let (a, bm, w) = car();
        let plant = PlantKind::MountainCar { alpha: ALPHA, b: B };
        let model = Model {
            plant,
            a: &a,
            b: &bm,
            w: &w,
        };
        let u = Vector1::new(0.7);
        let h = 1e-6;
        for x in [Vector2::new(0.0, 0.0), Vector2::new(0.4, -0.1), Vector2::new(-1.5, 0.3)] {
            let fd = |dx: Vector2<f64>, dw: Vector2<f64>| {
                let up = step_plant(plant, &a, &bm, &(x + dx), &u, &dw);
                let dn = step_plant(plant, &a, &bm, &(x - dx), &u, &(-dw));
                (up - dn) / (2.0 * h)
            };
            let mut f_num = Matrix2::zeros();
            let mut g_num = Matrix2::zeros();
            for j in 0..2 {
                let mut e = Vector2::zeros();
                e[j] = h;
                f_num.set_column(j, &fd(e, Vector2::zeros()));
                g_num.set_column(j, &fd(Vector2::zeros(), e));
            }
            // P = E_jj picks column j of F: F E_jj F^T = f_j f_j^T; the noise term is G W G^T.
            let zero = Matrix2::zeros();
            let (_, p0) = ekf_step(&model, &x, &zero, &u);
            let gwg = g_num * w * g_num.transpose();
            // Central differences of a map with third derivative <= alpha b^3: error ~ h^2.
            assert!((p0 - gwg).abs().max() < 1e-9, "{p0} vs {gwg}");
            for j in 0..2 {
                let mut p = Matrix2::zeros();
                p[(j, j)] = 1.0;
                let (_, pj) = ekf_step(&model, &x, &p, &u);
                let col = f_num.column(j);
                let want = col * col.transpose() + gwg;
                assert!((pj - want).abs().max() < 1e-8, "{pj} vs {want}");
            }
        }
    }

    /// The branch-free sin/cos of the angle in turns against libm's at negative and large
    /// angles too: the kernel's 1e-15 plus the angle's rounding to turns, eps |theta|.
    #[test]
    fn sin_cos_in_turns_is_libm_to_round_off() {
        for i in -200_000..=200_000 {
            let theta = i as f64 * 0.005_123;
            let (s, c) = sin_cos_turns(theta * FRAC_1_TAU);
            let tol = 1e-15 + f64::EPSILON * theta.abs();
            assert!((s - theta.sin()).abs() <= tol, "sin {theta}: {s} vs {}", theta.sin());
            assert!((c - theta.cos()).abs() <= tol, "cos {theta}: {c} vs {}", theta.cos());
        }
    }

    /// The mean step is the plant's map with zero noise to that round-off (alpha times the sine's
    /// error, plus one rounding of each sum).
    #[test]
    fn mean_is_the_plant_map_without_noise() {
        let (a, bm, w) = car();
        let plant = PlantKind::MountainCar { alpha: ALPHA, b: B };
        let model = Model {
            plant,
            a: &a,
            b: &bm,
            w: &w,
        };
        for i in -400..=400 {
            let x = Vector2::new(i as f64 * 0.731, 0.01 * i as f64);
            let u = Vector1::new(0.3);
            let (xn, _) = ekf_step(&model, &x, &Matrix2::zeros(), &u);
            let want = step_plant(plant, &a, &bm, &x, &u, &Vector2::zeros());
            let sin_err = 1e-15 + f64::EPSILON * (B * x[0]).abs();
            let tol = ALPHA * sin_err + 2.0 * f64::EPSILON * (xn[0].abs() + xn[1].abs());
            assert!((xn - want).abs().max() <= tol, "{xn} vs {want}");
        }
    }

    /// At delta = 0 the Jacobian is the system's A (the linearization): the covariance step
    /// equals A P A^T + G W G^T there.
    #[test]
    fn jacobian_at_the_equilibrium_is_the_linearization() {
        let (a, bm, w) = car();
        let model = Model {
            plant: PlantKind::MountainCar { alpha: ALPHA, b: B },
            a: &a,
            b: &bm,
            w: &w,
        };
        let p = Matrix2::new(0.3, 0.1, 0.1, 0.2);
        let x = Vector2::new(0.0, 0.25);
        let (xn, pn) = ekf_step(&model, &x, &p, &Vector1::new(-0.4));
        let g = Matrix2::new(1.0, 1.0, 0.0, 1.0);
        let want = a * p * a.transpose() + g * w * g.transpose();
        assert!((pn - want).abs().max() < 1e-15);
        // sin(0) = 0: the mean step is the linear one too, up to round-off.
        assert!((xn - (a * x + bm * Vector1::new(-0.4))).abs().max() < 1e-15);
    }

    /// On a linear plant `ekf` is `kalman`'s step, bit for bit.
    #[test]
    fn linear_plant_is_the_kalman_step() {
        let a = Matrix2::new(1.02, 0.1, 0.0, 0.95);
        let bm = Matrix2x1::new(0.0, 0.5);
        let w = Matrix2::new(0.02, 0.001, 0.001, 0.03);
        let model = Model {
            plant: PlantKind::Linear,
            a: &a,
            b: &bm,
            w: &w,
        };
        let x = Vector2::new(-1.5, 0.5);
        let p = Matrix2::new(0.3, 0.1, 0.1, 0.2);
        let u = Vector1::new(0.3);
        let (xe, pe) = ekf_step(&model, &x, &p, &u);
        assert_eq!(xe, a * x + bm * u);
        assert_eq!(pe, a * p * a.transpose() + w);
    }

    /// The cart-pole's and the pendulum's covariance step against central differences of
    /// `step_plant` in x and in w (G = I: w enters after the step), and the mean step against the
    /// plant's own map bit for bit; at the upright, F is the default A.
    fn check_euler_plant<const D: usize>(
        plant: PlantKind,
        a: SMatrix<f64, D, D>,
        b: SMatrix<f64, D, 1>,
        points: &[SVector<f64, D>],
    ) {
        let w = SMatrix::<f64, D, D>::from_fn(|i, j| if i == j { 0.01 * (i + 1) as f64 } else { 0.001 });
        let model = Model {
            plant,
            a: &a,
            b: &b,
            w: &w,
        };
        let u = Vector1::new(0.6);
        let h = 1e-6;
        for x in points {
            let fd = |dx: SVector<f64, D>, dw: SVector<f64, D>| {
                let up = step_plant(plant, &a, &b, &(x + dx), &u, &dw);
                let dn = step_plant(plant, &a, &b, &(x - dx), &u, &(-dw));
                (up - dn) / (2.0 * h)
            };
            let mut f_num = SMatrix::<f64, D, D>::zeros();
            let mut g_num = SMatrix::<f64, D, D>::zeros();
            for j in 0..D {
                let mut e = SVector::<f64, D>::zeros();
                e[j] = h;
                f_num.set_column(j, &fd(e, SVector::zeros()));
                g_num.set_column(j, &fd(SVector::zeros(), e));
            }
            assert!((g_num - SMatrix::<f64, D, D>::identity()).abs().max() < 1e-9);
            let (xn, p0) = ekf_step(&model, x, &SMatrix::zeros(), &u);
            assert_eq!(xn, step_plant(plant, &a, &b, x, &u, &SVector::zeros()));
            assert!((p0 - w).abs().max() < 1e-15, "{p0} vs {w}");
            for j in 0..D {
                let mut p = SMatrix::<f64, D, D>::zeros();
                p[(j, j)] = 1.0;
                let (_, pj) = ekf_step(&model, x, &p, &u);
                let col = f_num.column(j);
                let want = col * col.transpose() + w;
                assert!((pj - want).abs().max() < 1e-8, "at {x}, column {j}: {pj} vs {want}");
            }
        }
        let p = SMatrix::<f64, D, D>::from_fn(|i, j| if i == j { 0.2 } else { 0.05 });
        let (_, pn) = ekf_step(&model, &SVector::zeros(), &p, &u);
        assert!((pn - (a * p * a.transpose() + w)).abs().max() < 1e-14);
    }

    #[test]
    fn cart_pole_jacobians_match_finite_differences_of_the_plant() {
        let c = crate::config::CartPole::default();
        let (la, lb) = c.linearization();
        check_euler_plant(
            PlantKind::CartPole(c),
            SMatrix::<f64, 4, 4>::from_fn(|i, j| la[i][j]),
            SMatrix::<f64, 4, 1>::from_column_slice(&lb),
            &[
                SVector::<f64, 4>::new(0.0, 0.0, 0.0, 0.0),
                SVector::<f64, 4>::new(0.4, -0.3, 0.25, -0.8),
                SVector::<f64, 4>::new(-2.0, 1.0, -1.9, 2.5),
            ],
        );
    }

    #[test]
    fn pendulum_jacobians_match_finite_differences_of_the_plant() {
        let q = crate::config::Pendulum {
            damping: 0.4,
            ..Default::default()
        };
        let (la, lb) = q.linearization();
        check_euler_plant(
            PlantKind::Pendulum(q),
            Matrix2::from_fn(|i, j| la[i][j]),
            Matrix2x1::from_column_slice(&lb),
            &[Vector2::new(0.0, 0.0), Vector2::new(0.3, -1.0), Vector2::new(2.8, 3.0)],
        );
    }
}
