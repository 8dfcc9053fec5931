//! A learned scheduler (issue 20): one small network scores every system from its own features,
//! with shared weights (so the rule is permutation-equivariant and works for any M), against a
//! learned "nobody" score; the eligible systems that beat it transmit, best first. Trained with
//! PPO in the scheduling environment (sched_env.rs; `tailwncs.rl.scheduling`), where the policy
//! is the softmax over [scores, nobody], and evaluated here as its greedy choice.
//!
//! The features of system m at slot k (docs/model.md, "Learned scheduling"), each on its best
//! channel: ln(1 + beta), eligibility, p_hat, ln(1 + tr(Q Psi)), ln(1 + x_hat^T Q x_hat) and
//! asinh(VoI) with the value of information of voi.rs over the config's look-ahead.

use super::{top_by, want, Loops, Schedule, SlotView};
use crate::config::SimConfig;

/// Features per system.
pub use crate::observation::SCHEDULER_FEATURES as FEATURES;
use crate::observation::{class_features, CLASS_FEATURES};

/// The features of every system into `out` (M rows, row-major), from the slot's view, each row
/// followed by the system's class descriptors when `class` gives them (`observation::
/// class_features`); the view's `loops` must be filled (the scheduler prices).
pub fn features(view: &SlotView<'_>, class: Option<&[ClassRow]>, out: &mut [f64]) {
    let loops = view.loops.expect("features need the pricing stage");
    let width = FEATURES + class.map_or(0, |_| CLASS_FEATURES);
    for (m, row) in out.chunks_exact_mut(width).enumerate() {
        row[..FEATURES].copy_from_slice(&system_features(view, loops, m));
        if let Some(c) = class {
            row[FEATURES..].copy_from_slice(&c[m]);
        }
    }
}

/// One system's class descriptors.
pub type ClassRow = [f64; CLASS_FEATURES];

/// Every system's class descriptors (`observation::class_features`).
pub fn class_rows(cfg: &SimConfig) -> Vec<ClassRow> {
    cfg.systems
        .iter()
        .map(|s| class_features(cfg.d, &s.a, &s.q, &s.w, s.gain))
        .collect()
}

/// System m's features (see the module's docs).
pub fn system_features(view: &SlotView<'_>, loops: &Loops, m: usize) -> [f64; FEATURES] {
    let d = loops.d;
    let x = &loops.x_hat[m * d..(m + 1) * d];
    let psi = &loops.psi[m * d * d..(m + 1) * d * d];
    let q = &loops.q[m * d * d..(m + 1) * d * d];
    // tr(Q Psi) and x^T Q x, summed in row-major order.
    let mut tr = 0.0;
    let mut quad = 0.0;
    for i in 0..d {
        for j in 0..d {
            tr += q[i * d + j] * psi[j * d + i];
            quad += x[i] * q[i * d + j] * x[j];
        }
    }
    [
        view.beta[m].ln_1p(),
        if view.eligible[m] { 1.0 } else { 0.0 },
        view.p_hat[m],
        tr.max(0.0).ln_1p(),
        quad.max(0.0).ln_1p(),
        loops.value[m].asinh(),
    ]
}

pub use crate::network::Scorer;

/// The learned rule: the eligible systems whose score beats `nobody`, best first (ties to the
/// lowest index; a NaN score never transmits).
pub struct Learned {
    pub net: Scorer,
    pub horizon: usize,
    /// Each system's class descriptors, for a scorer that takes them.
    pub class: Option<Vec<ClassRow>>,
    feats: Vec<f64>,
    scores: Vec<f64>,
    ok: Vec<bool>,
    buf: (Vec<f64>, Vec<f64>),
}

impl Learned {
    pub fn new(net: Scorer, horizon: usize) -> Self {
        Learned {
            net,
            horizon,
            class: None,
            feats: Vec::new(),
            scores: Vec::new(),
            ok: Vec::new(),
            buf: (Vec::new(), Vec::new()),
        }
    }
}

impl Schedule for Learned {
    fn from_config(cfg: &SimConfig) -> Self {
        let sc = &cfg.scheduler;
        let mut l = Learned::new(
            sc.scorer
                .clone()
                .expect("validated: a scorer with `learned`"),
            sc.voi_horizon,
        );
        if l.net.takes_class() {
            l.class = Some(class_rows(cfg));
        }
        l
    }

    fn pricing(&self) -> Option<usize> {
        Some(self.horizon)
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        let m = view.beta.len();
        self.feats.resize(m * self.net.inputs(), 0.0);
        features(view, self.class.as_deref(), &mut self.feats);
        self.net.score_all(&self.feats, &mut self.scores, &mut self.buf);
        self.ok.clear();
        let nobody = self.net.nobody;
        self.ok.extend(
            self.scores
                .iter()
                .zip(view.eligible)
                .map(|(&s, &e)| e && s > nobody),
        );
        top_by(&self.scores, &self.ok, want(view), out, |s, bs| s > bs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::{Activation, Layer};
    use crate::policy::tanh;

    fn net(nobody: f64) -> Scorer {
        // score = 2 tanh(f0 - f2) - 1 (the other features weigh 0).
        Scorer {
            layers: vec![
                Layer::new(vec![1.0, 0.0, -1.0, 0.0, 0.0, 0.0], vec![0.0], 6, 1),
                Layer::new(vec![2.0], vec![-1.0], 1, 1),
            ],
            activation: Activation::Tanh,
            nobody,
        }
    }

    #[test]
    fn score_is_the_mlp() {
        let mut buf = (Vec::new(), Vec::new());
        let f = [0.7, 1.0, 0.2, 3.0, 4.0, 5.0];
        let want = 2.0 * tanh(0.7 - 0.2) - 1.0;
        assert_eq!(net(0.0).score(&f, &mut buf), want);
        assert!(net(0.0).validate().is_ok());
        let mut bad = net(0.0);
        bad.layers[1] = Layer::new(vec![1.0, 1.0], vec![0.0, 0.0], 1, 2);
        assert!(bad.validate().is_err());
        assert!(net(f64::NAN).validate().is_err());
    }

    /// The batch is `score` per system bit for bit, on every build the CPU has.
    #[test]
    fn score_all_is_score_per_system() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            ((seed >> 11) as f64) / (1u64 << 52) as f64 - 1.0
        };
        let mut layer = |n_in: usize, n_out: usize| {
            let w = (0..n_in * n_out).map(|_| next()).collect();
            let b = (0..n_out).map(|_| 0.1 * next()).collect();
            Layer::new(w, b, n_in, n_out)
        };
        let net = Scorer {
            layers: vec![layer(FEATURES, 32), layer(32, 32), layer(32, 1)],
            activation: Activation::Tanh,
            nobody: 0.0,
        };
        // Row counts around the lane widths (4 on AVX2, 8 on AVX-512) and a slot's worth.
        for rows in [0, 1, 3, 4, 5, 7, 8, 9, 16, 21, 37] {
            let feats: Vec<f64> = (0..rows * FEATURES).map(|i| (i as f64 * 0.37).sin() * 3.0).collect();
            let mut buf = (Vec::new(), Vec::new());
            for level in [
                crate::simd::Level::Portable,
                crate::simd::Level::Avx2,
                crate::simd::Level::Avx512,
            ] {
                let mut all = Vec::new();
                net.score_all_on(level, &feats, &mut all, &mut buf);
                assert_eq!(all.len(), rows);
                for (f, s) in feats.chunks_exact(FEATURES).zip(&all) {
                    assert_eq!(net.score(f, &mut buf).to_bits(), s.to_bits(), "{level:?} {rows} rows");
                }
            }
        }
    }

    #[test]
    fn ranks_the_eligible_systems_that_beat_nobody() {
        let d = 1;
        let loops = Loops {
            d,
            n: 1,
            x_hat: vec![0.0; 4],
            psi: vec![0.0; 4],
            v: vec![0.0; 4],
            gain: vec![0.0; 4],
            q: vec![1.0; 4],
            y: vec![1.0; 4],
            value: vec![0.0; 4],
        };
        // Ages 1, 5, 9, 3: scores rise with the age; system 2 cannot transmit.
        let beta = [1.0, 5.0, 9.0, 3.0];
        let p_hat = [0.0; 4];
        let eligible = [true, true, false, true];
        let view = |channels| SlotView {
            k: 0,
            channels,
            beta: &beta,
            p_hat: &p_hat,
            eligible: &eligible,
            rel_gain: &[1.0; 4],
            bound: &[],
            loops: Some(&loops),
        };
        let mut out = Vec::new();
        let mut learned = Learned::new(net(0.0), 1);
        learned.choose(&view(1), &mut || 0.5, &mut out);
        assert_eq!(out, vec![1]);
        out.clear();
        learned.choose(&view(4), &mut || 0.5, &mut out);
        assert_eq!(out, vec![1, 3, 0]);
        out.clear();
        // Nobody at 0.5: system 0's score 2 tanh(ln 2) - 1 = 0.2 no longer beats it.
        Learned::new(net(0.5), 1).choose(&view(4), &mut || 0.5, &mut out);
        assert_eq!(out, vec![1, 3]);
        out.clear();
        let mut silent = Learned::new(net(10.0), 1);
        silent.choose(&view(4), &mut || 0.5, &mut out);
        assert!(out.is_empty());
    }
}
