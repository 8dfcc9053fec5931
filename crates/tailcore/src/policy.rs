//! Control policies evaluated natively: zero, linear u = -K x, an MLP exported from
//! stable-baselines3, and the linear-Gaussian policy of the authors' scripts (MushroomRL's
//! `StateStdGaussianPolicy` with linear approximators), sampled every slot. Every action is
//! clipped to U = [u_min, u_max].

use crate::error::{check_finite, Error, Result};
pub use crate::network::{check_layers, forward_layers, forward_layers_batch, Activation, Layer};
pub use crate::observation::PolicyInput;
use crate::wire::flat;
use serde::{Deserialize, Deserializer};

/// An MLP actor: hidden layers with `activation`, a linear output layer, then optionally
/// tanh squashing and an affine map to the action box (SAC's convention), then the clip.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Mlp {
    pub layers: Vec<Layer>,
    pub activation: Activation,
    pub squash: bool,
    #[serde(deserialize_with = "flat")]
    pub out_scale: Vec<f64>,
    #[serde(deserialize_with = "flat")]
    pub out_offset: Vec<f64>,
    /// What the first layer takes: the state, then the features of `observation` (absent or
    /// None on the wire: the state alone).
    #[serde(rename = "observation", default, deserialize_with = "observation")]
    pub input: PolicyInput,
}

fn observation<'de, De: Deserializer<'de>>(de: De) -> std::result::Result<PolicyInput, De::Error> {
    Ok(Option::<PolicyInput>::deserialize(de)?.unwrap_or_default())
}

named_kinds! {
    /// The kinds of `Policy`, by name.
    pub enum PolicyKind ("policy.kind") {
        Zero = "zero",
        Linear = "linear",
        Mlp = "mlp",
        Gaussian = "gaussian",
    }
}

/// A policy; on the wire `{"kind": <PolicyKind name>, ...its fields}` (a test checks that the
/// tags are `PolicyKind::NAMES`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Policy {
    Zero,
    /// u = -K x, K row-major (N x D).
    Linear {
        #[serde(rename = "K", deserialize_with = "flat")]
        k: Vec<f64>,
    },
    Mlp(Mlp),
    /// u ~ N(W_mu x, diag(|W_sigma x| + 1e-6)^2), both row-major (N x D), no bias.
    Gaussian {
        #[serde(deserialize_with = "flat")]
        mean: Vec<f64>,
        #[serde(deserialize_with = "flat")]
        std: Vec<f64>,
    },
}

pub use crate::fastmath::tanh;

/// Floor added to the Gaussian policy's standard deviation (MushroomRL's `eps`).
pub const GAUSSIAN_STD_EPS: f64 = 1e-6;

impl Mlp {
    pub fn validate(&self, d: usize, n: usize) -> Result<()> {
        let width = check_layers("mlp", &self.layers, d + self.input.extra())?;
        if width != n || self.out_scale.len() != n || self.out_offset.len() != n {
            return Err(Error::invalid(
                "mlp",
                format!("{n} outputs (the action dimension)"),
                format!("{width}"),
            ));
        }
        Ok(())
    }

    /// Forward pass into `out` (length N), using `buf` as scratch.
    ///
    /// On x86-64 CPUs with AVX2 and FMA, and with AVX-512, the same code is compiled again for them
    /// and the widest is chosen at run time (`simd::level_up_to`), so the layer AXPYs and the
    /// branch-free tanh get the wider registers (AVX2: 1.45x on the shipped 2-16-16-1 policies;
    /// AVX-512 against AVX2 in benches/README.md, issue 31). Rust never fuses a * b + c on its own,
    /// so every build performs the same IEEE operations in the same order and gives identical bits
    /// (a test checks it): results do not depend on the CPU. Every system acts every slot in V2..Full,
    /// which makes this the simulator's hottest loop, and a wheel for baseline x86-64 could not
    /// use these instructions otherwise.
    pub fn forward(&self, x: &[f64], out: &mut [f64], buf: &mut (Vec<f64>, Vec<f64>)) {
        self.forward_on(
            crate::simd::level_up_to(crate::simd::Level::Avx512),
            x,
            out,
            buf,
        );
    }

    /// `forward` on the build for `level` (the portable one where the CPU lacks it), for benchmarks
    /// and tests: every build gives the same bits.
    pub fn forward_on(
        &self,
        level: crate::simd::Level,
        x: &[f64],
        out: &mut [f64],
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        #[cfg(target_arch = "x86_64")]
        if level.available() {
            use crate::simd::Level;
            match level {
                // SAFETY: the CPU has the features (`available`).
                Level::Avx512 => return unsafe { self.forward_avx512(x, out, buf) },
                Level::Avx2 => return unsafe { self.forward_avx2(x, out, buf) },
                Level::Portable => {}
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = level;
        self.forward_portable(x, out, buf);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn forward_avx512(&self, x: &[f64], out: &mut [f64], buf: &mut (Vec<f64>, Vec<f64>)) {
        self.forward_portable(x, out, buf);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn forward_avx2(&self, x: &[f64], out: &mut [f64], buf: &mut (Vec<f64>, Vec<f64>)) {
        self.forward_portable(x, out, buf);
    }

    /// `forward` of the `rows` inputs of `xs` (row-major, rows x inputs) at once, into `out`
    /// (rows x N, row-major): each row's outputs bit for bit those of `forward` on it. The
    /// activations are stored unit-major (unit i of every row contiguous), so each weight
    /// multiplies a run of rows: the SIMD lanes are different systems, while every row's sums
    /// keep `forward_layers`' order (bias, then w_0 a_0, w_1 a_1, ...). The simulator's act stage
    /// evaluates a slot's systems that share a policy in one call (issue 31), on the widest
    /// build, as `forward` does.
    pub fn forward_batch(
        &self,
        xs: &[f64],
        rows: usize,
        out: &mut [f64],
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        self.forward_batch_on(
            crate::simd::level_up_to(crate::simd::Level::Avx512),
            xs,
            rows,
            out,
            buf,
        );
    }

    /// `forward_batch` on the build for `level` (the portable one where the CPU lacks it).
    pub fn forward_batch_on(
        &self,
        level: crate::simd::Level,
        xs: &[f64],
        rows: usize,
        out: &mut [f64],
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        #[cfg(target_arch = "x86_64")]
        if level.available() {
            use crate::simd::Level;
            match level {
                // SAFETY: the CPU has the features (`available`).
                Level::Avx512 => return unsafe { self.forward_batch_avx512(xs, rows, out, buf) },
                Level::Avx2 => return unsafe { self.forward_batch_avx2(xs, rows, out, buf) },
                Level::Portable => {}
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = level;
        self.forward_batch_portable(xs, rows, out, buf);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn forward_batch_avx512(
        &self,
        xs: &[f64],
        rows: usize,
        out: &mut [f64],
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        self.forward_batch_portable(xs, rows, out, buf);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn forward_batch_avx2(
        &self,
        xs: &[f64],
        rows: usize,
        out: &mut [f64],
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        self.forward_batch_portable(xs, rows, out, buf);
    }

    #[inline(always)]
    fn forward_batch_portable(
        &self,
        xs: &[f64],
        rows: usize,
        out: &mut [f64],
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        let n_in = self.layers[0].n_in;
        let n = self.out_scale.len();
        assert!(
            xs.len() == rows * n_in && out.len() == rows * n,
            "forward_batch: {rows} rows need {} inputs and {} outputs, got {} and {}",
            rows * n_in,
            rows * n,
            xs.len(),
            out.len()
        );
        if rows == 0 {
            return;
        }
        let a = forward_layers_batch(&self.layers, self.activation, xs, rows, buf);
        for (j, unit) in a.chunks_exact(rows).enumerate() {
            for (r, &v) in unit.iter().enumerate() {
                let v = if self.squash { tanh(v) } else { v };
                out[r * n + j] = self.out_offset[j] + self.out_scale[j] * v;
            }
        }
    }

    #[inline(always)]
    fn forward_portable(&self, x: &[f64], out: &mut [f64], buf: &mut (Vec<f64>, Vec<f64>)) {
        let a = forward_layers(&self.layers, self.activation, x, buf);
        for (j, o) in out.iter_mut().enumerate() {
            let v = if self.squash { tanh(a[j]) } else { a[j] };
            *o = self.out_offset[j] + self.out_scale[j] * v;
        }
    }
}

impl Policy {
    /// What the policy observes (only an MLP may take more than the state).
    pub fn input(&self) -> PolicyInput {
        match self {
            Policy::Mlp(m) => m.input,
            _ => PolicyInput::State,
        }
    }

    pub fn validate(&self, d: usize, n: usize) -> Result<()> {
        match self {
            Policy::Zero => Ok(()),
            Policy::Linear { k } => {
                if k.len() != n * d {
                    return Err(Error::invalid(
                        "K",
                        format!("shape ({n}, {d})"),
                        format!("{} values", k.len()),
                    ));
                }
                check_finite("K", k.iter())
            }
            Policy::Mlp(m) => m.validate(d, n),
            Policy::Gaussian { mean, std } => {
                for (name, w) in [("mean", mean), ("std", std)] {
                    if w.len() != n * d {
                        return Err(Error::invalid(
                            name,
                            format!("shape ({n}, {d})"),
                            format!("{} values", w.len()),
                        ));
                    }
                    check_finite(name, w.iter())?;
                }
                Ok(())
            }
        }
    }

    /// Whether the action is random (it then takes N standard normals per evaluation).
    pub fn is_stochastic(&self) -> bool {
        matches!(self, Policy::Gaussian { .. })
    }

    /// Policy output for the standard normals `z` (used by stochastic policies only), clipped to
    /// [u_min, u_max].
    pub fn sample(
        &self,
        x: &[f64],
        z: &[f64],
        u_min: f64,
        u_max: f64,
        out: &mut [f64],
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        match self {
            Policy::Gaussian { mean, std } => {
                let d = x.len();
                for (j, o) in out.iter_mut().enumerate() {
                    let mu: f64 = (0..d).map(|i| mean[j * d + i] * x[i]).sum();
                    let sd: f64 =
                        (0..d).map(|i| std[j * d + i] * x[i]).sum::<f64>().abs() + GAUSSIAN_STD_EPS;
                    *o = (mu + sd * z[j]).max(u_min).min(u_max);
                }
            }
            _ => self.action(x, u_min, u_max, out, buf),
        }
    }

    /// Unclipped policy output.
    pub fn raw_action(&self, x: &[f64], out: &mut [f64], buf: &mut (Vec<f64>, Vec<f64>)) {
        match self {
            Policy::Zero => out.iter_mut().for_each(|o| *o = 0.0),
            Policy::Linear { k } => {
                let d = x.len();
                for (j, o) in out.iter_mut().enumerate() {
                    *o = -(0..d).map(|i| k[j * d + i] * x[i]).sum::<f64>();
                }
            }
            Policy::Mlp(m) => m.forward(x, out, buf),
            Policy::Gaussian { mean, .. } => {
                let d = x.len();
                for (j, o) in out.iter_mut().enumerate() {
                    *o = (0..d).map(|i| mean[j * d + i] * x[i]).sum::<f64>();
                }
            }
        }
    }

    /// Policy output clipped to [u_min, u_max].
    pub fn action(
        &self,
        x: &[f64],
        u_min: f64,
        u_max: f64,
        out: &mut [f64],
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        self.raw_action(x, out, buf);
        for o in out.iter_mut() {
            *o = o.max(u_min).min(u_max);
        }
    }

    /// The policy's offline linear fit Phi (N x D, row-major, u ~ -Phi x): exact for linear
    /// policies and the Gaussian policy's mean, least squares over the grid {-3, -2.4, ..., 3}^D of
    /// clipped actions for an MLP.
    pub fn offline_gain(&self, d: usize, n: usize, u_min: f64, u_max: f64) -> Vec<f64> {
        match self {
            Policy::Zero => vec![0.0; n * d],
            Policy::Linear { k } => k.clone(),
            Policy::Gaussian { mean, .. } => mean.iter().map(|v| -v).collect(),
            Policy::Mlp(_) => {
                let pts = 11usize;
                let total = pts.pow(d as u32);
                let mut xtx = vec![0.0; d * d];
                let mut xtu = vec![0.0; d * n];
                // The features beyond the state at their fresh values (a state received now).
                let mut x = vec![0.0; d + self.input().extra()];
                let mut u = vec![0.0; n];
                let mut buf = (Vec::new(), Vec::new());
                for idx in 0..total {
                    let mut r = idx;
                    for xi in x[..d].iter_mut() {
                        *xi = -3.0 + 0.6 * (r % pts) as f64;
                        r /= pts;
                    }
                    self.action(&x, u_min, u_max, &mut u, &mut buf);
                    for i in 0..d {
                        for j in 0..d {
                            xtx[i * d + j] += x[i] * x[j];
                        }
                        for j in 0..n {
                            xtu[i * n + j] += x[i] * u[j];
                        }
                    }
                }
                let xtx = nalgebra::DMatrix::from_row_slice(d, d, &xtx);
                let xtu = nalgebra::DMatrix::from_row_slice(d, n, &xtu);
                match crate::lyapunov::fit_gain_normal(&xtx, &xtu) {
                    Some(phi) => (0..n)
                        .flat_map(|j| (0..d).map(move |i| (j, i)))
                        .map(|(j, i)| phi[(j, i)])
                        .collect(),
                    None => vec![0.0; n * d],
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer(rng: &mut crate::rng::Rng, n_in: usize, n_out: usize) -> Layer {
        Layer::new(
            (0..n_in * n_out).map(|_| rng.normal()).collect(),
            (0..n_out).map(|_| 0.3 * rng.normal()).collect(),
            n_in,
            n_out,
        )
    }

    #[test]
    fn mlp_dispatch_gives_the_portable_bits() {
        let mut rng = crate::rng::Rng::for_run(5, 0);
        let mlp = Mlp {
            layers: vec![
                layer(&mut rng, 2, 16),
                layer(&mut rng, 16, 16),
                layer(&mut rng, 16, 1),
            ],
            activation: Activation::Tanh,
            squash: true,
            out_scale: vec![2.0],
            out_offset: vec![0.1],
            input: PolicyInput::State,
        };
        mlp.validate(2, 1).unwrap();
        let (mut b1, mut b2) = ((Vec::new(), Vec::new()), (Vec::new(), Vec::new()));
        for _ in 0..2000 {
            let x = [3.0 * rng.normal(), 3.0 * rng.normal()];
            let (mut o1, mut o2) = ([0.0], [0.0]);
            mlp.forward_portable(&x, &mut o2, &mut b2);
            for level in [crate::simd::Level::Avx2, crate::simd::Level::Avx512] {
                mlp.forward_on(level, &x, &mut o1, &mut b1);
                assert_eq!(o1[0].to_bits(), o2[0].to_bits(), "{level:?} {x:?}");
            }
            mlp.forward(&x, &mut o1, &mut b1);
            assert_eq!(o1[0].to_bits(), o2[0].to_bits(), "{x:?}");
        }
    }

    /// The batched forward pass against `forward` row by row, bit for bit, on every build, for
    /// batches of 1 to 70 rows (a partial SIMD register and several), two outputs, squashed and
    /// not, tanh and ReLU, and inputs with the policy's extra features.
    #[test]
    fn mlp_batch_is_forward_row_by_row() {
        let mut rng = crate::rng::Rng::for_run(9, 0);
        // Hidden widths of 16 (blocks of UNITS units) and 5 (one block and a unit alone).
        for (activation, squash, n, h) in [
            (Activation::Tanh, false, 1, 16),
            (Activation::Tanh, true, 2, 5),
            (Activation::Relu, false, 2, 16),
            (Activation::Tanh, false, 5, 16),
        ] {
            let mlp = Mlp {
                layers: vec![
                    layer(&mut rng, 4, h),
                    layer(&mut rng, h, 16),
                    layer(&mut rng, 16, n),
                ],
                activation,
                squash,
                out_scale: vec![2.0; n],
                out_offset: vec![0.1; n],
                input: PolicyInput::StateAgeCov,
            };
            mlp.validate(2, n).unwrap();
            let (mut b1, mut b2) = ((Vec::new(), Vec::new()), (Vec::new(), Vec::new()));
            for rows in [0usize, 1, 3, 7, 8, 9, 21, 70] {
                let xs: Vec<f64> = (0..rows * 4).map(|_| 3.0 * rng.normal()).collect();
                let mut want = vec![0.0; rows * n];
                for (x, o) in xs.chunks_exact(4).zip(want.chunks_exact_mut(n)) {
                    mlp.forward_portable(x, o, &mut b2);
                }
                for level in [
                    crate::simd::Level::Portable,
                    crate::simd::Level::Avx2,
                    crate::simd::Level::Avx512,
                ] {
                    let mut got = vec![f64::NAN; rows * n];
                    mlp.forward_batch_on(level, &xs, rows, &mut got, &mut b1);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&got), bits(&want), "{level:?} {rows} rows");
                }
            }
        }
    }

    #[test]
    fn mlp_linear_layer_equals_linear_policy() {
        let mlp = Mlp {
            layers: vec![Layer::new(vec![-0.5, -1.5], vec![0.0], 2, 1)],
            activation: Activation::Tanh,
            squash: false,
            out_scale: vec![1.0],
            out_offset: vec![0.0],
            input: PolicyInput::State,
        };
        let p = Policy::Mlp(mlp);
        p.validate(2, 1).unwrap();
        let lin = Policy::Linear { k: vec![0.5, 1.5] };
        let mut buf = (Vec::new(), Vec::new());
        let (mut a, mut b) = ([0.0], [0.0]);
        p.action(&[0.3, -2.0], -10.0, 10.0, &mut a, &mut buf);
        lin.action(&[0.3, -2.0], -10.0, 10.0, &mut b, &mut buf);
        assert!((a[0] - b[0]).abs() < 1e-15);
        let g = p.offline_gain(2, 1, -10.0, 10.0);
        assert!((g[0] - 0.5).abs() < 1e-12 && (g[1] - 1.5).abs() < 1e-12);
        lin.action(&[100.0, 0.0], -10.0, 10.0, &mut b, &mut buf);
        assert_eq!(b[0], -10.0);
    }
}
