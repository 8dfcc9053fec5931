//! Small dense networks evaluated natively: the layers of an MLP actor exported from
//! stable-baselines3 (policy.rs) and of the learned scheduler's scorer (scheduler/learned.rs),
//! with the one forward pass both use.

use crate::error::{check_finite, Error, Result};
use crate::fastmath::tanh;
use crate::observation::{CLASS_FEATURES, SCHEDULER_FEATURES};

named_kinds! {
    /// The hidden layers' activation.
    pub enum Activation ("activation") {
        Tanh = "tanh",
        Relu = "relu",
        Identity = "identity",
    }
}

#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(from = "crate::wire::LayerWire")]
pub struct Layer {
    /// Row-major (out x in).
    pub weight: Vec<f64>,
    pub bias: Vec<f64>,
    pub n_in: usize,
    pub n_out: usize,
    /// The weights input-major (in x out), so the forward pass is contiguous AXPYs over outputs.
    weight_t: Vec<f64>,
}

impl Layer {
    /// A layer from its row-major (n_out x n_in) weights and its bias.
    pub fn new(weight: Vec<f64>, bias: Vec<f64>, n_in: usize, n_out: usize) -> Self {
        let weight_t = if weight.len() == n_in * n_out {
            (0..n_in * n_out)
                .map(|idx| weight[(idx % n_out) * n_in + idx / n_out])
                .collect()
        } else {
            Vec::new() // refused by `check_layers`
        };
        Layer {
            weight,
            bias,
            n_in,
            n_out,
            weight_t,
        }
    }
}

/// Checks that `layers` chain from `n_in` inputs (each weight (out, in) row-major with its bias,
/// all finite); returns the last layer's width. Errors name `{prefix}.layers[i]`.
pub fn check_layers(prefix: &str, layers: &[Layer], n_in: usize) -> Result<usize> {
    if layers.is_empty() {
        return Err(Error::invalid(
            &format!("{prefix}.layers"),
            "at least one layer",
            "none",
        ));
    }
    let mut width = n_in;
    for (i, l) in layers.iter().enumerate() {
        let name = format!("{prefix}.layers[{i}]");
        if l.n_in != width
            || l.n_out == 0
            || l.weight.len() != l.n_in * l.n_out
            || l.weight_t.len() != l.weight.len()
            || l.bias.len() != l.n_out
        {
            return Err(Error::invalid(
                &name,
                format!("weight ({}, {width}) and bias ({})", l.n_out, l.n_out),
                format!(
                    "weight of {} values for ({}, {}), bias of {}",
                    l.weight.len(),
                    l.n_out,
                    l.n_in,
                    l.bias.len()
                ),
            ));
        }
        check_finite(&name, l.weight.iter().chain(&l.bias))?;
        width = l.n_out;
    }
    Ok(width)
}

/// A hidden layer's activation applied to its sums, in place (branch-free, so it vectorizes).
#[inline(always)]
fn activate(activation: Activation, sums: &mut [f64]) {
    // Plain loops, not `for_each`: a closure's `for_each` may be left out of line, and then it is
    // compiled for the baseline CPU instead of the caller's AVX2 or AVX-512 build.
    match activation {
        Activation::Tanh => {
            for s in sums.iter_mut() {
                *s = tanh(*s);
            }
        }
        Activation::Relu => {
            for s in sums.iter_mut() {
                *s = s.max(0.0);
            }
        }
        Activation::Identity => {}
    }
}

/// The layers applied to `x` (hidden layers with `activation`, the last one linear); the output
/// is the returned slice of `buf.0`.
///
/// Input-major: every unit's sum is bias + w_0 a_0 + w_1 a_1 + ... in that order (the numpy
/// reference sums the same way), but the n_out sums advance together instead of one
/// latency-bound chain each. Inlined into each caller's build (the MLP actor also has an AVX2
/// build); Rust never fuses a * b + c on its own, so every build gives the same bits.
#[inline(always)]
pub fn forward_layers<'b>(
    layers: &[Layer],
    activation: Activation,
    x: &[f64],
    buf: &'b mut (Vec<f64>, Vec<f64>),
) -> &'b [f64] {
    let (a, b) = buf;
    a.clear();
    a.extend_from_slice(x);
    let last = layers.len() - 1;
    for (i, l) in layers.iter().enumerate() {
        b.clear();
        b.extend_from_slice(&l.bias);
        for (&v, col) in a.iter().zip(l.weight_t.chunks_exact(l.n_out)) {
            for (acc, w) in b.iter_mut().zip(col) {
                *acc += w * v;
            }
        }
        if i < last {
            activate(activation, b);
        }
        std::mem::swap(a, b);
    }
    a
}

/// Rows per block of `forward_layers_batch`: one AVX-512 register of f64, two AVX2 ones.
const LANES: usize = 8;
/// Output units whose sums a block advances together: independent chains that hide the adder's
/// latency while their accumulators stay in registers (4 x 8 f64: 4 zmm or 8 ymm).
const UNITS: usize = 4;

/// `forward_layers` of the `rows` inputs of `xs` (row-major, rows x inputs) at once; the output
/// is the returned slice of `buf.0`, unit-major (output unit j of every row contiguous, row r at
/// `j * rows + r`).
///
/// The activations are unit-major with the rows padded to a multiple of `LANES` (the padding rows
/// start at 0 and never meet a real row), and each layer runs over blocks of `LANES` rows: for
/// `UNITS` output units at a time the block's sums stay in registers while the inputs stream
/// past, so every weight multiplies a full register of rows (no scalar tail, no store and reload
/// of the sums per input). Every row's sum is still bias + w_0 a_0 + w_1 a_1 + ... in that
/// order, so each row's values are its `forward_layers` values bit for bit.
#[inline(always)]
pub fn forward_layers_batch<'b>(
    layers: &[Layer],
    activation: Activation,
    xs: &[f64],
    rows: usize,
    buf: &'b mut (Vec<f64>, Vec<f64>),
) -> &'b [f64] {
    let n_in = layers[0].n_in;
    let stride = rows.div_ceil(LANES) * LANES;
    let (a, t) = buf;
    a.clear();
    a.resize(n_in * stride, 0.0);
    for (r, x) in xs.chunks_exact(n_in).enumerate() {
        for (i, &v) in x.iter().enumerate() {
            a[i * stride + r] = v;
        }
    }
    let last = layers.len() - 1;
    for (li, l) in layers.iter().enumerate() {
        t.clear();
        t.resize(l.n_out * stride, 0.0);
        for base in (0..stride).step_by(LANES) {
            let mut j = 0;
            while j + UNITS <= l.n_out {
                units_block::<UNITS>(l, a, t, stride, base, j);
                j += UNITS;
            }
            for j in j..l.n_out {
                units_block::<1>(l, a, t, stride, base, j);
            }
        }
        if li < last {
            activate(activation, t);
        }
        std::mem::swap(a, t);
    }
    // Unit j's rows to j * rows (left to right, so no copy overwrites what is still to move).
    let n_out = layers[last].n_out;
    if stride != rows {
        for j in 1..n_out {
            a.copy_within(j * stride..j * stride + rows, j * rows);
        }
    }
    a.truncate(n_out * rows);
    a
}

/// Units j .. j + U of layer `l` for the block of `LANES` rows at `base` (`forward_layers_batch`):
/// their sums from the bias, over the inputs in order, held in registers, then stored in `t`.
#[inline(always)]
fn units_block<const U: usize>(
    l: &Layer,
    a: &[f64],
    t: &mut [f64],
    stride: usize,
    base: usize,
    j: usize,
) {
    let mut acc = [[0.0; LANES]; U];
    for (q, row) in acc.iter_mut().enumerate() {
        *row = [l.bias[j + q]; LANES];
    }
    for i in 0..l.n_in {
        let av: &[f64; LANES] = a[i * stride + base..][..LANES]
            .try_into()
            .expect("a block of LANES rows");
        for (q, row) in acc.iter_mut().enumerate() {
            let w = l.weight[(j + q) * l.n_in + i];
            for (s, &v) in row.iter_mut().zip(av) {
                *s += w * v;
            }
        }
    }
    for (q, row) in acc.iter().enumerate() {
        t[(j + q) * stride + base..][..LANES].copy_from_slice(row);
    }
}

/// The learned scheduler's scoring network: hidden layers with `activation`, a linear output
/// layer of one unit (the score of a system from its features), and the score of "nobody".
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct Scorer {
    pub layers: Vec<Layer>,
    pub activation: Activation,
    pub nobody: f64,
}

impl Scorer {
    pub fn validate(&self) -> Result<()> {
        let n_in = self.layers.first().map_or(0, |l| l.n_in);
        if n_in != SCHEDULER_FEATURES && n_in != SCHEDULER_FEATURES + CLASS_FEATURES {
            return Err(Error::invalid(
                "scorer.layers[0]",
                format!(
                    "{SCHEDULER_FEATURES} inputs (the features) or {} (the features and the class \
                     descriptors)",
                    SCHEDULER_FEATURES + CLASS_FEATURES
                ),
                format!("{n_in} inputs"),
            ));
        }
        let width = check_layers("scorer", &self.layers, n_in)?;
        if width != 1 {
            return Err(Error::invalid(
                "scorer.layers",
                "a last layer of 1 output (the score)",
                format!("{width} outputs"),
            ));
        }
        check_finite("scorer.nobody", [self.nobody].iter())
    }

    /// Inputs per system: the features, then the class descriptors if the scorer takes them.
    pub fn inputs(&self) -> usize {
        self.layers[0].n_in
    }

    /// Whether the scorer takes the class descriptors after the features.
    pub fn takes_class(&self) -> bool {
        self.inputs() == SCHEDULER_FEATURES + CLASS_FEATURES
    }

    /// The score of one system from its features `f`.
    pub fn score(&self, f: &[f64], buf: &mut (Vec<f64>, Vec<f64>)) -> f64 {
        forward_layers(&self.layers, self.activation, f, buf)[0]
    }

    /// The scores of every system of a slot from their features (`feats`, M x F row-major) into
    /// `out` (M): one batched forward pass with the systems in the SIMD lanes
    /// (`forward_layers_batch`, issue 31), each `score` bit for bit (every row's sums keep
    /// `forward_layers`' order), on the widest build the CPU has (AVX-512, AVX2 or portable;
    /// `simd::level_up_to`), chosen once per slot rather than per system.
    pub fn score_all(&self, feats: &[f64], out: &mut Vec<f64>, buf: &mut (Vec<f64>, Vec<f64>)) {
        let level = crate::simd::level_up_to(crate::simd::Level::Avx512);
        self.score_all_on(level, feats, out, buf);
    }

    /// `score_all` on the build `level` (the portable one where the CPU lacks it).
    pub fn score_all_on(
        &self,
        level: crate::simd::Level,
        feats: &[f64],
        out: &mut Vec<f64>,
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        out.clear();
        #[cfg(target_arch = "x86_64")]
        if level.available() {
            use crate::simd::Level;
            match level {
                // SAFETY: the CPU has the features (`available`).
                Level::Avx512 => return unsafe { self.score_all_avx512(feats, out, buf) },
                Level::Avx2 => return unsafe { self.score_all_avx2(feats, out, buf) },
                Level::Portable => {}
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = level;
        self.score_all_portable(feats, out, buf);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn score_all_avx512(&self, feats: &[f64], out: &mut Vec<f64>, buf: &mut (Vec<f64>, Vec<f64>)) {
        self.score_all_portable(feats, out, buf);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn score_all_avx2(&self, feats: &[f64], out: &mut Vec<f64>, buf: &mut (Vec<f64>, Vec<f64>)) {
        self.score_all_portable(feats, out, buf);
    }

    #[inline(always)]
    fn score_all_portable(
        &self,
        feats: &[f64],
        out: &mut Vec<f64>,
        buf: &mut (Vec<f64>, Vec<f64>),
    ) {
        let rows = feats.len() / self.inputs();
        if rows == 0 {
            return;
        }
        // The last layer has one unit: the unit-major output is the M scores in order.
        out.extend_from_slice(forward_layers_batch(
            &self.layers,
            self.activation,
            feats,
            rows,
            buf,
        ));
    }
}

impl From<crate::wire::LayerWire> for Layer {
    fn from(w: crate::wire::LayerWire) -> Self {
        let (weight, n_in, n_out) = w.weight;
        Layer::new(weight, w.bias, n_in, n_out)
    }
}
