//! Criterion benchmarks of the tailcore kernels on the paper's sizes: D = 2 state dimensions,
//! N = 1 action, complex uplink channel F of 4 x 2, GPR window of 10 observations.
//!
//! Inputs are deterministic (drawn from `Rng::for_run(seed, 0)`). Timing settings (1 s of
//! measurement, 0.3 s of warm-up, 30 samples) are set on the `Criterion` config so that
//! command-line flags such as `--quick` or `--measurement-time` still override them.
//!
//! Run with `cargo bench -p tailcore --bench kernels` (add `-- gpr` to run one group).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use nalgebra::{Const, DMatrix, Matrix1, Matrix2, Matrix2x1, SMatrix, Vector2};
use std::hint::black_box;
use std::time::Duration;
use tailcore::arima::{self, ArimaOrder, ArimaWorkspace, BatchWorkspace, Lanes};
use tailcore::channel::{self, ChannelKind};
use tailcore::gpr::{self, GprFactor, GprHyper};
use tailcore::lyapunov;
use tailcore::policy::{Activation, Layer, Mlp, Policy};
use tailcore::rng::Rng;
use tailcore::scheduler::{self, CaParams, Queues};

/// State dimension D of the paper's plants.
const D: usize = 2;

/// GP hyperparameters (h, l, s, noise) used throughout.
const HP: GprHyper = GprHyper {
    h: 1.3,
    l: 0.8,
    s: 17.0,
    noise: 0.05,
};

/// Mountain-car plant of the paper: A = [[1 + alpha b, 1], [alpha b, 1]], B = [1, 1]^T with
/// alpha b = 0.0075.
fn mountain_car() -> (Matrix2<f64>, Matrix2x1<f64>) {
    (
        Matrix2::new(1.0075, 1.0, 0.0075, 1.0),
        Matrix2x1::new(1.0, 1.0),
    )
}

/// LQR gain of the mountain car with Q = I, R = 1.
fn mountain_car_lqr() -> nalgebra::Matrix1x2<f64> {
    let (a, b) = mountain_car();
    lyapunov::lqr_gain(&a, &b, &Matrix2::identity(), &Matrix1::new(1.0)).expect("LQR gain")
}

/// A random 2 x 2 SPD matrix L L^T + eps I.
fn spd2(rng: &mut Rng, eps: f64) -> Matrix2<f64> {
    let l = Matrix2::new(rng.normal(), 0.0, rng.normal(), rng.normal());
    let m = l * l.transpose() + Matrix2::identity() * eps;
    (m + m.transpose()) * 0.5
}

/// One complex block-fading draw: F = [Re; Im](Omega H) with Omega = I, row-major 4 x 2.
fn complex_channel(rng: &mut Rng) -> [f64; 8] {
    let kind = ChannelKind::Complex;
    let mut z = [0.0; 8];
    rng.fill_normal(&mut z[..kind.normals_per_draw(D)]);
    let omega = [1.0, 0.0, 0.0, 1.0];
    let mut f = [0.0; 8];
    channel::channel_from_normals(kind, D, &z, &omega, &mut f);
    f
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(30)
        .measurement_time(Duration::from_secs(1))
        .warm_up_time(Duration::from_millis(300))
}

fn bench_channel(c: &mut Criterion) {
    let mut rng = Rng::for_run(11, 0);
    let f_rows = complex_channel(&mut rng);
    let s = spd2(&mut rng, 0.1);
    let (p, n0) = (
        channel::dbm_to_mw(20.0),
        ChannelKind::Complex.noise_var(1.0),
    );

    let f_fix = SMatrix::<f64, 4, 2>::from_row_slice(&f_rows);
    let f_dyn = DMatrix::from_row_slice(4, 2, &f_rows);
    let s_dyn = DMatrix::from_row_slice(2, 2, s.as_slice());
    let s_inv = s.try_inverse().expect("S invertible");
    let ftf = f_fix.transpose() * f_fix;

    let mut g = c.benchmark_group("channel");
    g.bench_function("mmse_fixed_4x2", |b| {
        b.iter(|| channel::mmse(black_box(&f_fix), black_box(&s), black_box(p), n0).unwrap())
    });
    g.bench_function("mmse_dyn_4x2", |b| {
        b.iter(|| channel::mmse(black_box(&f_dyn), black_box(&s_dyn), black_box(p), n0).unwrap())
    });
    g.bench_function("mmse_cov_info_fixed_2x2", |b| {
        b.iter(|| {
            channel::mmse_cov_info(black_box(&s_inv), black_box(&ftf), black_box(p), n0).unwrap()
        })
    });
    g.finish();
}

/// `n` observation times 0, 1, ..., n-1 (time slots) and a row-major n x D target matrix.
fn gpr_window(rng: &mut Rng, n: usize) -> (Vec<f64>, Vec<f64>) {
    let t: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let y: Vec<f64> = (0..n * D).map(|_| rng.normal()).collect();
    (t, y)
}

fn bench_gpr(c: &mut Criterion) {
    let mut rng = Rng::for_run(12, 0);
    let (t10, y10) = gpr_window(&mut rng, 10);
    let (t6, y6) = gpr_window(&mut rng, 6);
    let (t200, y200) = gpr_window(&mut rng, 200);
    let y200_d0: Vec<f64> = y200.iter().step_by(D).copied().collect();
    let y10_d0: Vec<f64> = y10.iter().step_by(D).copied().collect();

    let mut g = c.benchmark_group("gpr");
    g.bench_function("factor_new_const10_n10", |b| {
        b.iter(|| {
            let y = |i: usize, d: usize| y10[i * D + d];
            GprFactor::new(Const::<10>, Const::<2>, black_box(&t10), y, black_box(HP)).unwrap()
        })
    });
    g.bench_function("factor_new_const10_n6", |b| {
        b.iter(|| {
            let y = |i: usize, d: usize| y6[i * D + d];
            GprFactor::new(Const::<10>, Const::<2>, black_box(&t6), y, black_box(HP)).unwrap()
        })
    });
    let factor = GprFactor::new(Const::<10>, Const::<2>, &t10, |i, d| y10[i * D + d], HP).unwrap();
    g.bench_function("predict_into_const10_n10", |b| {
        let mut mean = [0.0; D];
        b.iter(|| {
            let var = factor.predict_into(black_box(10.0), &mut mean);
            black_box((var, mean))
        })
    });
    g.bench_function("gpr_predict_n10", |b| {
        b.iter(|| {
            gpr::gpr_predict(
                black_box(&t10),
                black_box(&y10),
                D,
                black_box(10.0),
                black_box(HP),
            )
            .unwrap()
        })
    });
    g.bench_function("lml_grad_n10", |b| {
        b.iter(|| {
            gpr::gpr_log_marginal_likelihood_grad(black_box(&t10), black_box(&y10_d0), HP).unwrap()
        })
    });
    g.bench_function("lml_grad_n200", |b| {
        b.iter(|| {
            gpr::gpr_log_marginal_likelihood_grad(black_box(&t200), black_box(&y200_d0), HP)
                .unwrap()
        })
    });
    g.finish();
}

fn bench_gpr_refit(c: &mut Criterion) {
    let mut g = c.benchmark_group("gpr_refit");
    let mut rng = Rng::for_run(5, 0);
    let t: Vec<f64> = (0..5).map(|i| 100.0 + i as f64).collect();
    let y: Vec<f64> = (0..5).map(|_| rng.normal()).collect();
    let starts: Vec<[f64; 2]> = (0..9)
        .map(|_| {
            let (u, v) = (rng.uniform(), rng.uniform());
            [
                (1e-5f64).ln() + u * (1e10f64).ln(),
                (1e-2f64).ln() + v * (1e4f64).ln(),
            ]
        })
        .collect();
    let base = GprHyper {
        h: 1.0,
        l: 1.0,
        s: 1.0,
        noise: 1e-10,
    };
    let bounds = gpr::RefitBounds {
        amp: (1e-5, 1e5),
        l: (1e-2, 1e2),
    };
    g.bench_function("rbf_5_points_10_starts", |b| {
        b.iter(|| {
            gpr::gpr_fit_ml_unchecked(
                black_box(&t),
                black_box(&y),
                gpr::Kernel::Rbf,
                base,
                bounds,
                &starts,
            )
        })
    });
    g.finish();
}

/// 50 points of an ARMA(1,1) series y_t = c + phi y_{t-1} + e_t + theta e_{t-1}.
fn arma11(rng: &mut Rng, n: usize) -> Vec<f64> {
    let (c, phi, theta) = (0.2, 0.6, 0.3);
    let mut y = Vec::with_capacity(n);
    let (mut y_prev, mut e_prev) = (c / (1.0 - phi), 0.0);
    for _ in 0..n {
        let e = 0.5 * rng.normal();
        let v = c + phi * y_prev + e + theta * e_prev;
        y.push(v);
        y_prev = v;
        e_prev = e;
    }
    y
}

fn bench_arima(c: &mut Criterion) {
    let mut rng = Rng::for_run(13, 0);
    let order = ArimaOrder { p: 1, d: 0, q: 1 };
    let series = arma11(&mut rng, 51);
    // The window of this slot and the fit of the previous slot's window (the warm start).
    let y = &series[1..];
    let init = arima::arima_fit(&series[..50], order, None).unwrap();
    let params = arima::arima_fit(y, order, None).unwrap();

    let mut g = c.benchmark_group("arima");
    g.bench_function("arima_fit_101_n50_cold", |b| {
        b.iter(|| arima::arima_fit(black_box(y), order, None).unwrap())
    });
    g.bench_function("arima_fit_ws_101_n50_cold", |b| {
        let mut ws = ArimaWorkspace::default();
        b.iter(|| arima::arima_fit_ws(black_box(y), order, None, &mut ws))
    });
    g.bench_function("arima_fit_ws_101_n50_warm", |b| {
        let mut ws = ArimaWorkspace::default();
        b.iter(|| arima::arima_fit_ws(black_box(y), order, Some(black_box(&init)), &mut ws))
    });
    g.bench_function("arima_forecast_ws_101_n50", |b| {
        let mut ws = ArimaWorkspace::default();
        b.iter(|| arima::arima_forecast_ws(black_box(y), order, black_box(&params), &mut ws))
    });
    // One slot of V2 at M = 21: 42 warm refits of different windows, one by one and batched. Two
    // kinds of series: ARMA(1,1) ones, and integrated ones (y_t = y_{t-1} + v_t with an AR(1)
    // velocity, as the mountain car's position in V2's closed loop), whose fits sit near the unit
    // root, so that most Levenberg-Marquardt tries leave the admissible region and cost a solve
    // but no pass.
    let integrated = |rng: &mut Rng, n: usize| -> Vec<f64> {
        let (mut y, mut v) = (0.0, 0.0);
        (0..n)
            .map(|_| {
                v = 0.9 * v + 0.1 * rng.normal();
                y += v;
                y
            })
            .collect()
    };
    let kinds: [(&str, Vec<Vec<f64>>); 2] = [
        ("arma11", (0..42).map(|_| arma11(&mut rng, 51)).collect()),
        (
            "integrated",
            (0..42).map(|_| integrated(&mut rng, 51)).collect(),
        ),
    ];
    for (kind, slot) in &kinds {
        let inits: Vec<Vec<f64>> = slot
            .iter()
            .map(|s| arima::arima_fit(&s[..50], order, None).unwrap())
            .collect();
        let ys: Vec<&[f64]> = slot.iter().map(|s| &s[1..]).collect();
        let init_refs: Vec<Option<&[f64]>> = inits.iter().map(|v| Some(v.as_slice())).collect();
        g.bench_function(format!("slot_42_warm_fits_{kind}_one_by_one"), |b| {
            let mut ws = ArimaWorkspace::default();
            b.iter(|| {
                for (y, init) in ys.iter().zip(&init_refs) {
                    black_box(arima::arima_fit_forecast_ws(y, order, *init, &mut ws));
                }
            })
        });
        for lanes in [Lanes::Portable4, Lanes::Avx2x4, Lanes::Avx512x8] {
            if !lanes.available() {
                continue;
            }
            g.bench_function(format!("slot_42_warm_fits_{kind}_batched_{lanes:?}"), |b| {
                let (mut ws, mut out) = (BatchWorkspace::default(), Vec::new());
                b.iter(|| {
                    arima::arima_fit_forecast_batch_with(
                        lanes,
                        black_box(&ys),
                        order,
                        &init_refs,
                        &mut ws,
                        &mut out,
                    )
                })
            });
        }
    }
    g.finish();
}

fn bench_lyapunov(c: &mut Criterion) {
    let mut rng = Rng::for_run(14, 0);
    let (a, bm) = mountain_car();
    let q = Matrix2::identity();
    let r = Matrix1::new(1.0);
    let k = mountain_car_lqr();
    let ac = a - bm * k;
    assert!(lyapunov::is_schur_stable(&ac));
    let z = lyapunov::dlyap(&ac, &q).unwrap();

    // 20 x 2 states and the actions of a noisy linear policy u = -K x + 0.01 n.
    let x = DMatrix::from_fn(20, D, |_, _| rng.normal());
    let u = DMatrix::from_fn(20, 1, |i, _| {
        -(k[(0, 0)] * x[(i, 0)] + k[(0, 1)] * x[(i, 1)]) + 0.01 * rng.normal()
    });

    let x_hat = Vector2::new(rng.normal(), rng.normal());
    let psi = spd2(&mut rng, 0.05);
    let v = spd2(&mut rng, 0.01) * 0.1;
    let w = Matrix2::identity() * 0.02;
    let zeta = 0.1;

    let mut g = c.benchmark_group("lyapunov");
    g.bench_function("dare_2x2", |b| {
        b.iter(|| lyapunov::dare(black_box(&a), black_box(&bm), &q, &r).unwrap())
    });
    g.bench_function("lqr_gain_2x2", |b| {
        b.iter(|| lyapunov::lqr_gain(black_box(&a), black_box(&bm), &q, &r).unwrap())
    });
    g.bench_function("dlyap_2x2", |b| {
        b.iter(|| lyapunov::dlyap(black_box(&ac), black_box(&q)).unwrap())
    });
    g.bench_function("fit_gain_dyn_20x2", |b| {
        b.iter(|| lyapunov::fit_gain(black_box(&x), black_box(&u)).unwrap())
    });
    g.bench_function("upsilon_gamma_2x2", |b| {
        b.iter(|| {
            lyapunov::upsilon_gamma(
                black_box(&a),
                black_box(&bm),
                black_box(&k),
                black_box(&z),
                black_box(&x_hat),
                black_box(&psi),
                black_box(&v),
                black_box(&w),
                black_box(zeta),
            )
        })
    });
    let (ups, gam) = lyapunov::upsilon_gamma(&a, &bm, &k, &z, &x_hat, &psi, &v, &w, zeta);
    g.bench_function("g_l", |b| {
        b.iter(|| lyapunov::g_l(black_box(ups), black_box(gam)))
    });
    g.finish();
}

/// Per-system inputs of one scheduling slot over `m` systems.
struct SchedState {
    queues: Vec<Queues>,
    beta: Vec<f64>,
    p_hat: Vec<f64>,
    eligible: Vec<bool>,
    gl: Vec<f64>,
    weights: Vec<f64>,
}

fn sched_state(rng: &mut Rng, m: usize, b_max: f64) -> SchedState {
    SchedState {
        queues: (0..m)
            .map(|_| Queues {
                qb: b_max * rng.uniform(),
                qp: 2.0 * rng.uniform(),
                qc: 2.0 * rng.uniform(),
            })
            .collect(),
        beta: (0..m)
            .map(|_| 1.0 + (10.0 * rng.uniform()).floor())
            .collect(),
        p_hat: (0..m).map(|_| rng.uniform()).collect(),
        eligible: (0..m).map(|_| rng.uniform() < 0.8).collect(),
        gl: (0..m).map(|_| rng.uniform()).collect(),
        weights: vec![0.0; m],
    }
}

fn bench_scheduler(c: &mut Criterion) {
    let mut rng = Rng::for_run(15, 0);
    let prm = CaParams {
        v: 1000.0,
        psi_beta: 1.0,
        psi_p: 1.0,
        b_max: 100.0,
    };
    let mut g = c.benchmark_group("scheduler");
    for m in [6usize, 1000] {
        let init = sched_state(&mut rng, m, prm.b_max);
        g.bench_function(format!("control_aware_step_m{m}"), |b| {
            // Each step starts from the same state; cloning it is not timed.
            b.iter_batched_ref(
                || SchedState {
                    queues: init.queues.clone(),
                    beta: init.beta.clone(),
                    p_hat: init.p_hat.clone(),
                    eligible: init.eligible.clone(),
                    gl: init.gl.clone(),
                    weights: init.weights.clone(),
                },
                |st| {
                    scheduler::control_aware_step(
                        &mut st.queues,
                        &mut st.beta,
                        &st.p_hat,
                        &st.eligible,
                        &st.gl,
                        &mut st.weights,
                        black_box(&prm),
                    )
                },
                BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

/// A 2-64-64-1 tanh MLP actor with SAC's tanh squashing, weights ~ N(0, 1/n_in).
fn mlp(rng: &mut Rng, hidden: usize) -> Mlp {
    mlp_with_input(rng, hidden, tailcore::policy::PolicyInput::State)
}

/// The same actor taking the state and the features of `input` (observation.rs).
fn mlp_with_input(rng: &mut Rng, hidden: usize, input: tailcore::policy::PolicyInput) -> Mlp {
    let sizes = [D + input.extra(), hidden, hidden, 1];
    let layers = sizes
        .windows(2)
        .map(|w| {
            let (n_in, n_out) = (w[0], w[1]);
            let scale = 1.0 / (n_in as f64).sqrt();
            Layer::new(
                (0..n_in * n_out).map(|_| scale * rng.normal()).collect(),
                (0..n_out).map(|_| 0.1 * rng.normal()).collect(),
                n_in,
                n_out,
            )
        })
        .collect();
    Mlp {
        layers,
        activation: Activation::Tanh,
        squash: true,
        out_scale: vec![1.0],
        out_offset: vec![0.0],
        input,
    }
}

fn bench_policy(c: &mut Criterion) {
    let mut rng = Rng::for_run(16, 0);
    let k = mountain_car_lqr();
    let linear = Policy::Linear {
        k: vec![k[(0, 0)], k[(0, 1)]],
    };
    let mlp64 = Policy::Mlp(mlp(&mut rng, 64));
    // The shipped tail and classic policies' size.
    let mlp16 = Policy::Mlp(mlp(&mut rng, 16));
    linear.validate(D, 1).unwrap();
    mlp64.validate(D, 1).unwrap();
    mlp16.validate(D, 1).unwrap();
    let x = [rng.normal(), rng.normal()];
    let (u_min, u_max) = (-1.0, 1.0);

    let mut g = c.benchmark_group("policy");
    for (name, pol) in [
        ("action_linear", &linear),
        ("action_mlp_2_16_16_1", &mlp16),
        ("action_mlp_2_64_64_1", &mlp64),
    ] {
        g.bench_function(name, |b| {
            let mut out = [0.0; 1];
            let mut buf = (Vec::with_capacity(64), Vec::with_capacity(64));
            b.iter(|| {
                pol.action(black_box(&x), u_min, u_max, &mut out, &mut buf);
                black_box(out[0])
            })
        });
    }
    // What the slot loop does per acting controller: build the input (observation::fill), then
    // the forward pass; the state-only and the age-aware (state, ln beta, ln(1 + tr Sigma))
    // shipped sizes side by side.
    let aware16 = Policy::Mlp(mlp_with_input(
        &mut rng,
        16,
        tailcore::policy::PolicyInput::StateAgeCov,
    ));
    aware16.validate(D, 1).unwrap();
    for (name, pol) in [
        ("input_and_action_mlp_2_16_16_1", &mlp16),
        ("input_and_action_mlp_4_16_16_1_age_aware", &aware16),
    ] {
        g.bench_function(name, |b| {
            let mut out = [0.0; 1];
            let mut buf = (Vec::with_capacity(64), Vec::with_capacity(64));
            let mut inp = Vec::with_capacity(D + 2);
            b.iter(|| {
                tailcore::observation::fill(
                    pol.input(),
                    black_box(&x),
                    black_box(7.0),
                    black_box(0.35),
                    &mut inp,
                );
                pol.action(&inp, u_min, u_max, &mut out, &mut buf);
                black_box(out[0])
            })
        });
    }
    // The age-aware forward pass on each build, side by side (issue 31: the policy is about half
    // of a max-age + kalman + aware slot).
    if let Policy::Mlp(net) = &aware16 {
        let inp = [x[0], x[1], 7f64.ln(), 0.35f64.ln_1p()];
        for level in [
            tailcore::simd::Level::Portable,
            tailcore::simd::Level::Avx2,
            tailcore::simd::Level::Avx512,
        ] {
            if level.available() {
                g.bench_function(format!("forward_mlp_4_16_16_1_{}", level.name()), |b| {
                    let mut out = [0.0; 1];
                    let mut buf = (Vec::with_capacity(64), Vec::with_capacity(64));
                    b.iter(|| {
                        net.forward_on(level, black_box(&inp), &mut out, &mut buf);
                        black_box(out[0])
                    })
                });
            }
        }
    }
    g.bench_function("tanh_x64", |b| {
        let xs: Vec<f64> = (0..64).map(|i| -4.0 + 0.125 * i as f64).collect();
        let mut out = vec![0.0; 64];
        b.iter(|| {
            for (o, x) in out.iter_mut().zip(black_box(&xs)) {
                *o = tailcore::policy::tanh(*x);
            }
            black_box(out[0])
        })
    });
    g.bench_function("libm_tanh_x64", |b| {
        let xs: Vec<f64> = (0..64).map(|i| -4.0 + 0.125 * i as f64).collect();
        let mut out = vec![0.0; 64];
        b.iter(|| {
            for (o, x) in out.iter_mut().zip(black_box(&xs)) {
                *o = x.tanh();
            }
            black_box(out[0])
        })
    });
    g.finish();
}

/// The paper's fleet of M linearized mountain cars (Q = I, Y = 1, eta = 0.1, W = 0.01 I, x0 =
/// [-1.5, 0]) under the LQR policy, fixed power 28.2 dBm of P_max 30 dBm on the complex channel,
/// one run of `horizon` slots on one thread.
fn slot_config(
    m: usize,
    horizon: usize,
    scheduler: tailcore::config::SchedulerKind,
    predictor: tailcore::config::PredictorKind,
    channels: usize,
) -> tailcore::config::SimConfig {
    use tailcore::config::{
        ArimaConfig, ArimaData, ChannelConfig, CommCost, ControlConfig, GprData, GprOptions,
        PlantKind, PredictorConfig, ReceiverKind, RunConfig, SchedulerConfig, SimConfig,
        SystemSpec, TailKind,
    };
    use tailcore::gpr::{Kernel, RefitBounds};
    let k = mountain_car_lqr();
    let w = vec![0.01, 0.0, 0.0, 0.01];
    let system = SystemSpec {
        plant: PlantKind::MountainCar {
            alpha: 0.0025,
            b: 3.0,
        },
        a: vec![1.0075, 1.0, 0.0075, 1.0],
        b: vec![1.0, 1.0],
        w: w.clone(),
        w_factor: vec![0.1, 0.0, 0.0, 0.1],
        q: vec![1.0, 0.0, 0.0, 1.0],
        y: vec![1.0],
        eta: vec![0.1, 0.1],
        tail: TailKind::Any,
        x0: vec![-1.5, 0.0],
        policy: 0,
        gain: 1.0,
    };
    SimConfig {
        d: D,
        n: 1,
        systems: vec![system; m],
        channel: ChannelConfig {
            kind: ChannelKind::Complex,
            channels,
            power: channel::PowerPolicy::Fixed {
                p_mw: 10f64.powf(2.82),
            },
            p_max_mw: 1000.0,
            n0: 1.0,
            bandwidth: 1.0,
            gamma0: 100.0,
            omega_obs: vec![1.0, 0.0, 0.0, 1.0],
            s_prior: vec![1.0, 0.0, 0.0, 1.0],
            receiver: ReceiverKind::Mmse,
            fading_rho: 0.0,
        },
        scheduler: SchedulerConfig {
            kind: scheduler,
            scorer: None,
            v: 1000.0,
            zeta: 0.1,
            voi_horizon: 5,
            dpp_aoi_budget: m as f64,
            dpp_power_budget: 0.5,
            last_system_bound: false,
            loss_aware: false,
        },
        predictor: PredictorConfig {
            kind: predictor,
            gpr: GprOptions {
                kernel: Kernel::Periodic,
                hyper: HP,
                data: GprData::Receptions,
                window: 10,
                lag: 0,
                refit: false,
                restarts: 0,
                bounds: RefitBounds {
                    amp: (1e-5, 1e5),
                    l: (1e-2, 1e2),
                },
            },
            arima: ArimaConfig {
                order: ArimaOrder { p: 1, d: 0, q: 1 },
                window: 50,
                data: ArimaData::Series,
            },
            shadows: Vec::new(),
        },
        control: ControlConfig {
            policies: vec![Policy::Linear {
                k: vec![k[(0, 0)], k[(0, 1)]],
            }],
            u_min: -10.0,
            u_max: 10.0,
            action_scale: 1.0,
            gain_window: 20,
        },
        comm: CommCost {
            psi_beta: 1.0,
            psi_p: 1.0,
        },
        run: RunConfig {
            horizon,
            runs: 1,
            run_offset: 0,
            seed: 7,
            threads: 1,
            warmup_slots: 0,
            divergence_bound: 1e6,
            trajectory_runs: vec![],
            injected: None,
        },
    }
}

/// The max-age + kalman + aware slot (issue 31, item 3): the shipped age-aware policy `tail_age`
/// (4-16-16-1 tanh, read from the package data) acting for M = 21 mountain cars, a whole horizon
/// of 1000 slots on one thread (time / 21000 per plant-slot). The act stage's batch (stage 6a)
/// evaluates the 21 systems' policy in one forward pass; benches/README.md compares builds
/// before and after it.
fn bench_act(c: &mut Criterion) {
    use tailcore::config::{PredictorKind, SchedulerKind};
    use tailcore::sim::simulate;
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../python/tailwncs/data/policies/tail_age.json"
    );
    let text = std::fs::read_to_string(path).expect("the shipped tail_age.json");
    let mut spec: serde_json::Value = serde_json::from_str(&text).expect("policy JSON");
    spec.as_object_mut().expect("an object").remove("meta");
    let policy: Policy = serde_json::from_value(spec).expect("an MLP policy");
    let mut cfg = slot_config(21, 1000, SchedulerKind::MaxAge, PredictorKind::Kalman, 1);
    cfg.control.policies = vec![policy];
    cfg.validate().expect("valid config");
    whole_horizon(&cfg);
    let mut g = c.benchmark_group("act");
    g.sample_size(15);
    g.bench_function("max_age_kalman_aware_m21_c1_k1000", |b| {
        b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
    });
    g.finish();
}

/// A benchmark that times a run stopped early by divergence would not time a whole horizon.
fn whole_horizon(cfg: &tailcore::config::SimConfig) {
    let out = tailcore::sim::simulate(cfg).expect("simulate");
    assert!(
        out.iter().all(|o| o.diverged_slot < 0),
        "a benchmarked run diverged: it would not time a whole horizon"
    );
}

/// Whole horizons (1000 slots, one run, one thread) of the simulator per scheduler, with the
/// Kalman predictor at M = 21 and 6, and C = 1 against C = 2: the time of a slot is the horizon's
/// time / 1000, of a plant-slot that / M.
fn bench_slot_loop(c: &mut Criterion) {
    use tailcore::config::{PredictorKind, SchedulerKind};
    use tailcore::sim::simulate;
    let mut g = c.benchmark_group("slot_loop");
    g.sample_size(15);
    let schedulers = [
        ("max_age", SchedulerKind::MaxAge),
        ("round_robin", SchedulerKind::RoundRobin),
        ("voi", SchedulerKind::Voi),
        ("dpp", SchedulerKind::Dpp),
        ("whittle", SchedulerKind::Whittle),
        ("control_aware", SchedulerKind::ControlAware),
        ("learned", SchedulerKind::Learned),
    ];
    for m in [21usize, 6] {
        for (name, kind) in schedulers {
            let mut cfg = slot_config(m, 1000, kind, PredictorKind::Kalman, 1);
            cfg.scheduler.scorer = (kind == SchedulerKind::Learned).then(scorer);
            whole_horizon(&cfg);
            g.bench_function(format!("{name}_kalman_m{m}_c1_k1000"), |b| {
                b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
            });
        }
    }
    for (name, kind) in [
        ("max_age", SchedulerKind::MaxAge),
        ("round_robin", SchedulerKind::RoundRobin),
        ("voi", SchedulerKind::Voi),
    ] {
        let cfg = slot_config(21, 1000, kind, PredictorKind::Kalman, 2);
        whole_horizon(&cfg);
        g.bench_function(format!("{name}_kalman_m21_c2_k1000"), |b| {
            b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
        });
    }
    g.finish();
}

/// The slot with correlated fading and path losses against the paper's i.i.d. uplink, side by
/// side: max-age + kalman at M = 21, C = 1 and 2, 1000 slots (issue 29: at most 1.1x).
fn bench_fading(c: &mut Criterion) {
    use tailcore::config::{PredictorKind, SchedulerKind};
    use tailcore::sim::simulate;
    let mut g = c.benchmark_group("fading");
    g.sample_size(20);
    for channels in [1usize, 2] {
        for (name, rho, spread_db) in [("iid", 0.0, 0.0), ("gauss_markov_pathloss", 0.9, 6.0)] {
            let mut cfg = slot_config(
                21,
                1000,
                SchedulerKind::MaxAge,
                PredictorKind::Kalman,
                channels,
            );
            cfg.channel.fading_rho = rho;
            for (i, s) in cfg.systems.iter_mut().enumerate() {
                s.gain = 10f64.powf(-spread_db * (i % 3) as f64 / 30.0);
            }
            whole_horizon(&cfg);
            g.bench_function(
                format!("{name}_max_age_kalman_m21_c{channels}_k1000"),
                |b| b.iter(|| simulate(black_box(&cfg)).expect("simulate")),
            );
        }
    }
    // The rules that price the success probability (docs/model.md decision 30) against the same
    // rules without it, on the lossy uplink: the index's extra trace per system and slot, the
    // value's one multiply.
    for (name, kind) in [
        ("whittle", SchedulerKind::Whittle),
        ("voi", SchedulerKind::Voi),
    ] {
        for aware in [false, true] {
            let mut cfg = slot_config(21, 1000, kind, PredictorKind::Kalman, 1);
            cfg.channel.fading_rho = 0.9;
            for (i, s) in cfg.systems.iter_mut().enumerate() {
                s.gain = 10f64.powf(-6.0 * (i % 3) as f64 / 30.0);
            }
            cfg.scheduler.loss_aware = aware;
            whole_horizon(&cfg);
            let tag = if aware { "loss_aware" } else { "loss_blind" };
            g.bench_function(format!("{tag}_{name}_kalman_m21_c1_k1000"), |b| {
                b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
            });
        }
    }
    g.finish();
}

/// One predictor step (predict, then observe the slot) of `kalman` and `ekf` on the mountain car
/// (D = 2, N = 1), side by side (issue 29: `ekf` at most 2x `kalman` per predicted slot), through
/// the `Predictor` enum as the slot loop calls it; time / 30 is the cost per predicted slot.
/// `_30_slots`: one predictor over V1's age cycle at M = 30 (a reception, then 29 slots rolled
/// forward), each step waiting for the last (its latency); `_30_systems`: one slot of 30
/// independent predictors, one of them receiving, as the slot loop steps a slot's systems (their
/// throughput: a predictor's next step comes a whole slot of other work later).
fn bench_predictor(c: &mut Criterion) {
    use tailcore::config::{PlantKind, PredictorKind, SchedulerKind};
    use tailcore::draws::Draws;
    use tailcore::predictor::{Context, Model, Observation, Predictor, Scratch};
    let cfg = slot_config(1, 30, SchedulerKind::RoundRobin, PredictorKind::Kalman, 1);
    let (a, b) = mountain_car();
    let w = Matrix2::identity() * 0.01;
    let model = || Model {
        plant: PlantKind::MountainCar {
            alpha: 0.0025,
            b: 3.0,
        },
        a: &a,
        b: &b,
        w: &w,
    };
    let x0 = Vector2::new(-1.5, 0.0);
    let rx = (Vector2::new(-0.5, 0.1), Matrix2::identity() * 0.01);
    let u = Matrix1::new(0.05);
    let mut g = c.benchmark_group("predictor");
    for (name, kind) in [
        ("kalman", PredictorKind::Kalman),
        ("ekf", PredictorKind::Ekf),
    ] {
        let mut pred = Predictor::<D, 1>::from_config(&cfg, kind, x0);
        let mut draws = Draws::new(Rng::for_run(3, 0), None, 1, 30, 1);
        let mut scratch = Scratch::default();
        g.bench_function(format!("{name}_mountain_car_30_slots"), |bch| {
            bch.iter(|| {
                for k in 0..30 {
                    let mut ctx = Context {
                        model: model(),
                        m: 0,
                        last_rx: rx.0,
                        draws: &mut draws,
                        scratch: &mut scratch,
                    };
                    let (x_hat, psi) = black_box(pred.predict(k, &mut ctx));
                    let fresh = (k == 0).then_some(rx);
                    let obs = Observation {
                        k,
                        fresh,
                        used: fresh.map_or(x_hat, |f| f.0),
                        u: black_box(u),
                        psi,
                    };
                    pred.observe(&obs, &model());
                }
            })
        });
        let mut preds: Vec<_> = (0..30)
            .map(|_| Predictor::<D, 1>::from_config(&cfg, kind, x0))
            .collect();
        let mut k = 0usize;
        g.bench_function(format!("{name}_mountain_car_30_systems"), |bch| {
            bch.iter(|| {
                for (m, pred) in preds.iter_mut().enumerate() {
                    let mut ctx = Context {
                        model: model(),
                        m,
                        last_rx: rx.0,
                        draws: &mut draws,
                        scratch: &mut scratch,
                    };
                    let (x_hat, psi) = black_box(pred.predict(k, &mut ctx));
                    let fresh = (k % 30 == m).then_some(rx);
                    let obs = Observation {
                        k,
                        fresh,
                        used: fresh.map_or(x_hat, |f| f.0),
                        u: black_box(u),
                        psi,
                    };
                    pred.observe(&obs, &model());
                }
                k += 1;
            })
        });
    }
    g.finish();
}

/// A scorer of the shipped learned scheduler's shape (6 -> 32 -> 32 -> 1, tanh), fixed weights.
fn scorer() -> tailcore::network::Scorer {
    use tailcore::network::{Activation, Layer};
    let mut rng = Rng::for_run(5, 0);
    let mut layer = |n_in: usize, n_out: usize| {
        let w = (0..n_in * n_out).map(|_| 0.3 * rng.normal()).collect();
        Layer::new(w, vec![0.0; n_out], n_in, n_out)
    };
    tailcore::network::Scorer {
        layers: vec![layer(6, 32), layer(32, 32), layer(32, 1)],
        activation: Activation::Tanh,
        nobody: -10.0,
    }
}

/// The learned scheduler's scores of one slot of M = 21 systems (`Scorer::score_all`, the
/// shipped scorer's shape), the features of a slot of the slot_loop fleet's spread.
fn bench_scorer(c: &mut Criterion) {
    let net = scorer();
    let mut rng = Rng::for_run(6, 0);
    let feats: Vec<f64> = (0..21 * 6).map(|_| rng.normal()).collect();
    let (mut out, mut buf) = (Vec::new(), (Vec::new(), Vec::new()));
    let mut g = c.benchmark_group("scorer");
    g.bench_function("score_all_m21", |b| {
        b.iter(|| {
            net.score_all(black_box(&feats), &mut out, &mut buf);
            black_box(out[0])
        })
    });
    g.finish();
}

/// One step of the scheduling environment (sched_env.rs) at 64 environments of M = 21 (the
/// slot_loop fleet, Kalman predictor, pricing over 20 slots), round-robin picks; the time per
/// env-step is this / 64. Episodes of 1000 slots, so a step is almost never a reset.
fn bench_sched_env(c: &mut Criterion) {
    use tailcore::config::{PredictorKind, SchedulerKind};
    use tailcore::sched_env::{SchedEnvBatch, OBS_COLS};
    let (e, m) = (64usize, 21usize);
    let mut g = c.benchmark_group("sched_env");
    g.sample_size(20);
    let cfgs = (0..e)
        .map(|_| {
            let mut cfg = slot_config(m, 1000, SchedulerKind::Voi, PredictorKind::Kalman, 1);
            cfg.scheduler.voi_horizon = 20;
            cfg
        })
        .collect();
    let mut env = SchedEnvBatch::new(cfgs, m).expect("valid configs");
    let per = m * OBS_COLS;
    let (mut obs, mut term) = (vec![0.0; e * per], vec![0.0; e * per]);
    let mut costs = vec![0.0; e * m * 2];
    let (mut sched, mut ok) = (vec![0i64; e], vec![false; e]);
    let (mut rew, mut te, mut tr) = (vec![0.0; e], vec![false; e], vec![false; e]);
    env.reset(&mut obs).expect("reset");
    let mut k = 0i64;
    g.bench_function("step_e64_m21_c1", |b| {
        b.iter(|| {
            k += 1;
            let acts = vec![k % m as i64; e];
            env.step(
                &acts, &mut obs, &mut term, &mut costs, &mut sched, &mut ok, &mut rew, &mut te,
                &mut tr,
            )
            .expect("step");
            black_box(rew[0])
        })
    });
    g.finish();
}

fn bench_rng(c: &mut Criterion) {
    let mut g = c.benchmark_group("rng");
    g.bench_function("normal", |b| {
        let mut rng = Rng::for_run(17, 0);
        // Box-Muller: one call in two draws a fresh pair, the other returns the spare.
        b.iter(|| black_box(rng.normal()))
    });
    g.finish();
}

/// The published scripts' options (issue 21) on whole horizons of V2's loop (round robin, ARIMA,
/// M = 6, K = 300: the authors' scripts' M = 6 runs): the ARIMA data as published (55 slots of
/// fits on the K + 1 row, then the 50-entry window) against the series, the receiver as
/// published against the MMSE one (V1, no predictor), and V1 watched by four shadow predictors.
fn bench_published(c: &mut Criterion) {
    use tailcore::config::{ArimaData, PredictorKind, ReceiverKind, SchedulerKind};
    use tailcore::sim::simulate;
    let mut g = c.benchmark_group("published");
    g.sample_size(10);
    for (name, data) in [
        ("series", ArimaData::Series),
        ("as_published", ArimaData::AsPublished),
    ] {
        let mut cfg = slot_config(6, 300, SchedulerKind::RoundRobin, PredictorKind::Arima, 1);
        cfg.predictor.arima.data = data;
        whole_horizon(&cfg);
        g.bench_function(format!("arima_{name}_m6_k300"), |b| {
            b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
        });
    }
    for (name, rx) in [
        ("mmse", ReceiverKind::Mmse),
        ("as_published", ReceiverKind::AsPublished),
    ] {
        let mut cfg = slot_config(21, 1000, SchedulerKind::RoundRobin, PredictorKind::None, 1);
        cfg.channel.receiver = rx;
        whole_horizon(&cfg);
        g.bench_function(format!("receiver_{name}_m21_k1000"), |b| {
            b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
        });
    }
    let mut cfg = slot_config(6, 300, SchedulerKind::RoundRobin, PredictorKind::None, 1);
    whole_horizon(&cfg);
    g.bench_function("v1_m6_k300", |b| {
        b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
    });
    cfg.predictor.shadows = [
        PredictorKind::Arima,
        PredictorKind::Gpr,
        PredictorKind::Kalman,
        PredictorKind::None,
    ]
    .to_vec();
    g.bench_function("v1_shadows4_m6_k300", |b| {
        b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
    });
    g.finish();
}

/// The value of information at the look-ahead H = 20 (issue 31), side by side: the kernel
/// as the formula reads (`value_direct`, one libm exp at a time) against the shipped two-pass one,
/// for one mountain-car system with the tail cost; then whole horizons (M = 21, C = 1, kalman,
/// 1000 slots) of the rules that price against max-age in the same run.
fn bench_pricing(c: &mut Criterion) {
    use tailcore::config::{PredictorKind, SchedulerKind};
    use tailcore::scheduler::voi::{self, Lookahead, VoiScratch, Weights};
    use tailcore::sim::simulate;
    use tailcore::simd::Level;
    let mut g = c.benchmark_group("pricing");
    let (a, b) = mountain_car();
    let phi = mountain_car_lqr();
    let w = Matrix2::identity() * 0.01;
    let q = Matrix2::identity();
    let y = Matrix1::new(1.0);
    let eta = [0.1, 0.1];
    let wts = Weights {
        q: &q,
        y: &y,
        eta: &eta,
    };
    let look = Lookahead::new(&a, &w, 20);
    let x = Vector2::new(-0.4, 0.05);
    let psi = Matrix2::new(0.08, 0.02, 0.02, 0.05);
    let v = Matrix2::new(0.01, 0.0, 0.0, 0.01);
    g.bench_function("voi_value_direct_h20", |bch| {
        bch.iter(|| voi::value_direct(&look, &a, &b, &phi, &wts, black_box(&x), &psi, &v))
    });
    let mut sc = VoiScratch::default();
    g.bench_function("voi_value_h20", |bch| {
        bch.iter(|| voi::value(&look, &a, &b, &phi, &wts, black_box(&x), &psi, &v, &mut sc))
    });
    // The second pass alone: the 2 H D = 80 tail moments of one value.
    let mu: Vec<f64> = (0..80).map(|i| -0.5 + 0.0125 * i as f64).collect();
    let s2: Vec<f64> = (0..80).map(|i| 0.01 + 0.002 * i as f64).collect();
    let eta = vec![0.1; 80];
    let mut out = vec![0.0; 80];
    for level in [Level::Portable, Level::Avx2, Level::Avx512] {
        if level.available() {
            g.bench_function(format!("tail_second_moments_x80_{}", level.name()), |bch| {
                bch.iter(|| {
                    voi::tail_second_moments_with(level, black_box(&mu), &s2, &eta, &mut out)
                })
            });
        }
    }
    g.sample_size(15);
    for (name, kind) in [
        ("max_age", SchedulerKind::MaxAge),
        ("voi", SchedulerKind::Voi),
        ("dpp", SchedulerKind::Dpp),
        ("learned", SchedulerKind::Learned),
    ] {
        let mut cfg = slot_config(21, 1000, kind, PredictorKind::Kalman, 1);
        cfg.scheduler.voi_horizon = 20;
        cfg.scheduler.scorer = (kind == SchedulerKind::Learned).then(scorer);
        whole_horizon(&cfg);
        g.bench_function(format!("{name}_h20_kalman_m21_c1_k1000"), |bch| {
            bch.iter(|| simulate(black_box(&cfg)).expect("simulate"))
        });
    }
    g.finish();
}

/// Every scheduler's cost per plant-slot from M = 10 to M = 10^4 (issue 31: flat within 1.5x, no
/// quadratic ranking or pricing): whole horizons of 100 slots (kalman, LQR, C = 1, the pricing
/// rules at H = 5), so that a plant's age stays within the horizon where no run diverges; the
/// time per plant-slot is the horizon's time / (100 M).
fn bench_scale(c: &mut Criterion) {
    use tailcore::config::{PredictorKind, SchedulerKind};
    use tailcore::sim::simulate;
    let mut g = c.benchmark_group("scale");
    g.sample_size(10);
    g.warm_up_time(Duration::from_millis(100));
    for kind in SchedulerKind::ALL {
        if *kind == SchedulerKind::External {
            continue;
        }
        for m in [10usize, 100, 1000, 10_000] {
            let mut cfg = slot_config(m, 100, *kind, PredictorKind::Kalman, 1);
            cfg.scheduler.scorer = (*kind == SchedulerKind::Learned).then(scorer);
            whole_horizon(&cfg);
            g.bench_function(format!("{}_m{m}_k100", kind.name()), |b| {
                b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
            });
        }
    }
    g.finish();
}

/// Whole horizons per plant (issue 32: the cart-pole and the pendulum at most 1.5x the mountain
/// car per plant-slot): `slot_config`'s fleet (max_age, kalman, LQR, M = 21, 1000 slots) with
/// every system a mountain car, a pendulum or a cart-pole, each at its linearization's LQR gain
/// (Q = I, Y = 1). The new plants' noise is W = 1e-5 I and x0 0.1 rad off upright; the pendulum
/// steps dt = 0.02 like the cart-pole. Time / 21000 is the cost per plant-slot; the cart-pole's
/// includes everything else of a D = 4 slot (receiver, Kalman step, bounds), not only its step,
/// which `cart_pole_linearized` (its (A, B) as a linear plant) times without the step.
fn bench_plants(c: &mut Criterion) {
    use tailcore::config::{CartPole, Pendulum, PlantKind, PredictorKind, SchedulerKind};
    use tailcore::sim::simulate;
    let (m, k) = (21usize, 1000usize);
    let base = slot_config(m, k, SchedulerKind::MaxAge, PredictorKind::Kalman, 1);
    let eye = |d: usize, v: f64| -> Vec<f64> {
        (0..d * d)
            .map(|i| if i % (d + 1) == 0 { v } else { 0.0 })
            .collect()
    };
    let with_plant = |plant: PlantKind, a: Vec<f64>, b: Vec<f64>, x0: Vec<f64>, gain: Vec<f64>| {
        let d = x0.len();
        let mut cfg = base.clone();
        cfg.d = d;
        for s in &mut cfg.systems {
            s.plant = plant;
            s.a = a.clone();
            s.b = b.clone();
            s.w = eye(d, 1e-5);
            s.w_factor = eye(d, 1e-5f64.sqrt());
            s.q = eye(d, 1.0);
            s.eta = vec![0.1; d];
            s.x0 = x0.clone();
        }
        cfg.channel.omega_obs = eye(d, 1.0);
        cfg.channel.s_prior = eye(d, 1.0);
        cfg.control.policies = vec![Policy::Linear { k: gain }];
        cfg
    };
    let cart = CartPole::default();
    let (ca, cb) = cart.linearization();
    let (ca, cb) = (
        SMatrix::<f64, 4, 4>::from_fn(|i, j| ca[i][j]),
        SMatrix::<f64, 4, 1>::from_column_slice(&cb),
    );
    let cart_k = lyapunov::lqr_gain(
        &ca,
        &cb,
        &SMatrix::<f64, 4, 4>::identity(),
        &Matrix1::new(1.0),
    )
    .expect("cart-pole LQR gain");
    let pend = Pendulum {
        dt: 0.02,
        ..Pendulum::default()
    };
    let (pa, pb) = pend.linearization();
    let (pa, pb) = (
        Matrix2::from_fn(|i, j| pa[i][j]),
        Matrix2x1::from_column_slice(&pb),
    );
    let pend_k = lyapunov::lqr_gain(&pa, &pb, &Matrix2::identity(), &Matrix1::new(1.0))
        .expect("pendulum LQR gain");
    let cfgs = [
        ("mountain_car", base.clone()),
        (
            "pendulum",
            with_plant(
                PlantKind::Pendulum(pend),
                pa.transpose().as_slice().to_vec(),
                pb.as_slice().to_vec(),
                vec![0.1, 0.0],
                pend_k.as_slice().to_vec(),
            ),
        ),
        (
            "cart_pole",
            with_plant(
                PlantKind::CartPole(cart),
                ca.transpose().as_slice().to_vec(),
                cb.as_slice().to_vec(),
                vec![0.0, 0.0, 0.1, 0.0],
                cart_k.as_slice().to_vec(),
            ),
        ),
        // The cart-pole's linearization stepped as a linear plant: the same D = 4 slot without
        // the nonlinear step, which separates the step's cost from the dimension's.
        (
            "cart_pole_linearized",
            with_plant(
                PlantKind::Linear,
                ca.transpose().as_slice().to_vec(),
                cb.as_slice().to_vec(),
                vec![0.0, 0.0, 0.1, 0.0],
                cart_k.as_slice().to_vec(),
            ),
        ),
    ];
    let mut g = c.benchmark_group("plants");
    g.sample_size(10);
    for (name, cfg) in cfgs {
        cfg.validate().expect("valid config");
        whole_horizon(&cfg);
        g.bench_function(format!("{name}_max_age_kalman_lqr_m21_k1000"), |b| {
            b.iter(|| simulate(black_box(&cfg)).expect("simulate"))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_channel, bench_gpr, bench_gpr_refit, bench_arima, bench_lyapunov, bench_scheduler,
        bench_policy, bench_rng, bench_slot_loop, bench_fading, bench_sched_env, bench_published,
        bench_predictor, bench_pricing, bench_scale, bench_plants, bench_act, bench_scorer
}
criterion_main!(benches);
