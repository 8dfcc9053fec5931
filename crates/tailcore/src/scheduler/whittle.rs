//! Whittle index for the remote estimation of Gauss-Markov loops (docs/model.md, decision 22).
//!
//! Tripathi and Modiano ("A Whittle index approach to minimizing functions of age of
//! information", Allerton 2019, arXiv 1908.10438) show that the estimation error of an LTI source
//! x' = A x + w, sampled without error, is a function of its AoI alone,
//! f(h) = tr(Q E_h) with E_h = sum_{j<h} A^j W A^j^T, and that for a reliable channel and a
//! non-decreasing f the Whittle index of a source at age h is
//!   W(h) = h f(h+1) - sum_{j=1..h} f(j).
//! (Ornee and Sun, arXiv 2305.04809, derive the same structure for Gauss-Markov processes over
//! parallel channels.) Here the channel is reliable given the CSI: an eligible system that
//! transmits is received. Each slot the eligible system of largest index transmits (ties to the
//! lowest index; the C largest on C sub-channels). W(h+1) - W(h) = (h+1)(f(h+2) - f(h+1)) >= 0, so on identical loops the index
//! orders systems by age: the rule is max-age; loops that are more unstable, noisier or weigh
//! more in the cost come first on a heterogeneous fleet.
//!
//! The index is carried incrementally per system (E_h, f(h+1) and sum_{j<=h} f(j)), reset on each
//! reception, so a slot costs O(M D^3) whatever the age.

use super::{want, Outcome, Schedule, SlotView};
use crate::config::{SimConfig, SystemSpec};

/// Per-system constants and the running terms of the index.
pub struct Whittle {
    d: usize,
    /// A, W and Q of each system, row-major D x D.
    a: Vec<f64>,
    w: Vec<f64>,
    q: Vec<f64>,
    /// E_{h+1} (row-major D x D) at each system's current age h.
    e_next: Vec<f64>,
    /// f(h+1) and sum_{j=1..h} f(j) at each system's age h.
    f_next: Vec<f64>,
    f_sum: Vec<f64>,
    /// The index of every system at its age before this slot.
    pub index: Vec<f64>,
    tmp: Vec<f64>,
}

impl Whittle {
    /// `a`, `w`, `q`: M blocks of D x D, row-major. Every system starts at age 1.
    pub fn new(d: usize, a: Vec<f64>, w: Vec<f64>, q: Vec<f64>) -> Self {
        let m = a.len() / (d * d);
        let mut s = Whittle {
            d,
            a,
            w,
            q,
            e_next: vec![0.0; m * d * d],
            f_next: vec![0.0; m],
            f_sum: vec![0.0; m],
            index: vec![0.0; m],
            tmp: vec![0.0; 2 * d * d],
        };
        for i in 0..m {
            s.reset(i);
        }
        s
    }

    /// Age 1: f_sum = f(1) = tr(Q W), E_2 = A W A^T + W, f_next = f(2).
    fn reset(&mut self, i: usize) {
        let dd = self.d * self.d;
        let r = i * dd..(i + 1) * dd;
        self.e_next[r.clone()].copy_from_slice(&self.w[r]);
        self.f_sum[i] = 0.0;
        self.f_next[i] = trace_prod(
            &self.q[i * dd..(i + 1) * dd],
            &self.e_next[i * dd..(i + 1) * dd],
            self.d,
        );
        self.advance(i);
        self.index[i] = self.f_next[i] - self.f_sum[i];
    }

    /// One more slot without a reception (age h to h+1): f_sum += f(h+1),
    /// E_{h+2} = A E_{h+1} A^T + W, f_next = f(h+2).
    fn advance(&mut self, i: usize) {
        let (d, dd) = (self.d, self.d * self.d);
        let r = i * dd..(i + 1) * dd;
        let (q, a, w) = (&self.q[r.clone()], &self.a[r.clone()], &self.w[r.clone()]);
        let e = &mut self.e_next[r];
        self.f_sum[i] += self.f_next[i];
        let (ae, next) = self.tmp.split_at_mut(dd);
        for row in 0..d {
            for col in 0..d {
                let mut s = 0.0;
                for j in 0..d {
                    s += a[row * d + j] * e[j * d + col];
                }
                ae[row * d + col] = s;
            }
        }
        for row in 0..d {
            for col in 0..d {
                let mut s = 0.0;
                for j in 0..d {
                    s += ae[row * d + j] * a[col * d + j];
                }
                next[row * d + col] = s + w[row * d + col];
            }
        }
        e.copy_from_slice(next);
        self.f_next[i] = trace_prod(q, e, d);
    }
}

/// tr(Q E) for row-major D x D blocks.
fn trace_prod(q: &[f64], e: &[f64], d: usize) -> f64 {
    let mut t = 0.0;
    for i in 0..d {
        for j in 0..d {
            t += q[i * d + j] * e[j * d + i];
        }
    }
    t
}

impl Schedule for Whittle {
    fn from_config(cfg: &SimConfig) -> Self {
        let flat = |f: fn(&SystemSpec) -> &Vec<f64>| -> Vec<f64> {
            cfg.systems
                .iter()
                .flat_map(|s| f(s).iter().copied())
                .collect()
        };
        Whittle::new(cfg.d, flat(|s| &s.a), flat(|s| &s.w), flat(|s| &s.q))
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        super::voi::top_largest(&self.index, view.eligible, want(view), out);
    }

    fn update(&mut self, out: &Outcome<'_>) {
        for i in 0..self.index.len() {
            if out.beta[i] == 1.0 {
                self.reset(i);
            } else {
                self.advance(i);
                let h = out.beta[i];
                self.index[i] = h * self.f_next[i] - self.f_sum[i];
            }
        }
    }
}
