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
//!
//! With `loss_aware` (docs/model.md decision 30) a system is eligible in a slot with its success
//! probability p (`ChannelConfig::success_probability`), independently from slot to slot, and the base
//! station sees the CSI before it schedules, so a scheduled eligible system is received. Under the
//! threshold policy "transmit when the age is at least H and the channel reaches gamma_0", a cycle
//! from age 1 spends H - 1 slots passive and then a Geometric(p) number of slots waiting for a
//! good channel: its expected length is L_H = H - 1 + 1/p and its expected cost
//! S(H-1) + G(H) + lambda, with S(h) = sum_{j<=h} f(j), G(h) = sum_{t>=0} (1-p)^t f(h+t) and
//! lambda the price of one transmission. Equating the average costs of the thresholds h and h+1
//! (N_{h+1} - N_h = p G(h+1) for N_h = S(h-1) + G(h)) gives the index
//!   W_p(h) = p G(h+1) (h - 1 + 1/p) - S(h-1) - G(h),
//! which is Tripathi and Modiano's at p = 1 and, for f(h) = h, Kadota et al.'s
//! (p/2) h (h + 2/p - 1) divided by p (Kadota, Sinha, Uysal-Biyikoglu, Singh and Modiano, IEEE/ACM
//! ToN 2018: there the outcome is unknown when the rule decides, so each try is paid; here only the
//! successful one is). Since E_{h+t} = A^t E_h A^t^T + E_t, G(h) = tr(P E_h) + ((1-p)/p) tr(P W)
//! with P = Q + (1-p) A^T P A, which exists iff (1-p) rho(A)^2 < 1, the critical loss rate of
//! Sinopoli et al. ("Kalman filtering with intermittent observations", IEEE TAC 2004). A loop
//! past it cannot be held at a finite error even when served at every chance: its index is
//! +infinity, and such loops go first, in order of age.

use super::{want, Outcome, Schedule, SlotView};
use crate::config::{SimConfig, SystemSpec};
use crate::observation::trace_prod;
use crate::lyapunov::dlyap_unchecked;
use nalgebra::DMatrix;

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
    /// With success probabilities: per system p, P of G (row-major D x D; empty when p = 1 or
    /// the loop is past its critical loss rate), ((1-p)/p) tr(P W), and the running
    /// S(h-1), tr(P E_h) and tr(P E_{h+1}).
    lossy: Option<Lossy>,
}

struct Lossy {
    p: Vec<f64>,
    pm: Vec<Vec<f64>>,
    g0: Vec<f64>,
    s_prev: Vec<f64>,
    g_cur: Vec<f64>,
    g_next: Vec<f64>,
}

impl Whittle {
    /// `a`, `w`, `q`: M blocks of D x D, row-major. Every system starts at age 1.
    pub fn new(d: usize, a: Vec<f64>, w: Vec<f64>, q: Vec<f64>) -> Self {
        Whittle::build(d, a, w, q, None)
    }

    /// Every system at age 1, with or without success probabilities.
    fn build(d: usize, a: Vec<f64>, w: Vec<f64>, q: Vec<f64>, lossy: Option<Lossy>) -> Self {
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
            lossy,
        };
        for i in 0..m {
            s.reset(i);
        }
        s
    }

    /// The index with success probabilities `p` (one per system, in [0, 1]; module docs).
    pub fn with_success(d: usize, a: Vec<f64>, w: Vec<f64>, q: Vec<f64>, p: Vec<f64>) -> Self {
        let m = p.len();
        let dd = d * d;
        let mut pm = Vec::with_capacity(m);
        let mut g0 = Vec::with_capacity(m);
        for i in 0..m {
            let pi = p[i];
            if pi >= 1.0 {
                pm.push(Vec::new());
                g0.push(0.0);
                continue;
            }
            let beta = 1.0 - pi;
            let blk = |v: &Vec<f64>| DMatrix::from_row_slice(d, d, &v[i * dd..(i + 1) * dd]);
            let sol = if pi > 0.0 {
                dlyap_unchecked(&(blk(&a) * beta.sqrt()), &blk(&q))
            } else {
                None
            };
            match sol {
                Some(pmat) => {
                    let flat: Vec<f64> = pmat.transpose().iter().copied().collect();
                    g0.push(beta / pi * trace_prod(&flat, &w[i * dd..(i + 1) * dd], d));
                    pm.push(flat);
                }
                None => {
                    pm.push(Vec::new());
                    g0.push(f64::INFINITY);
                }
            }
        }
        let lossy = Lossy {
            p,
            pm,
            g0,
            s_prev: vec![0.0; m],
            g_cur: vec![0.0; m],
            g_next: vec![0.0; m],
        };
        Whittle::build(d, a, w, q, Some(lossy))
    }

    /// W_p(h) from the running terms at age `h` (module docs); None where p = 1.
    fn lossy_index(&self, i: usize, h: f64) -> Option<f64> {
        let l = self.lossy.as_ref()?;
        if l.pm[i].is_empty() {
            return (l.g0[i] == f64::INFINITY).then_some(f64::INFINITY);
        }
        let p = l.p[i];
        let g_next = l.g_next[i] + l.g0[i];
        let g_cur = l.g_cur[i] + l.g0[i];
        Some(p * g_next * (h - 1.0 + 1.0 / p) - l.s_prev[i] - g_cur)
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
        if let Some(l) = self.lossy.as_mut() {
            // Age 0 (E_0 = 0) before the advance to age 1.
            l.g_next[i] = if l.pm[i].is_empty() {
                0.0
            } else {
                trace_prod(&l.pm[i], &self.e_next[i * dd..(i + 1) * dd], self.d)
            };
        }
        self.advance(i);
        self.index[i] = match self.lossy_index(i, 1.0) {
            Some(x) => x,
            None => self.f_next[i] - self.f_sum[i],
        };
    }

    /// One more slot without a reception (age h to h+1): f_sum += f(h+1),
    /// E_{h+2} = A E_{h+1} A^T + W, f_next = f(h+2).
    fn advance(&mut self, i: usize) {
        let (d, dd) = (self.d, self.d * self.d);
        let r = i * dd..(i + 1) * dd;
        let (q, a, w) = (&self.q[r.clone()], &self.a[r.clone()], &self.w[r.clone()]);
        let e = &mut self.e_next[r];
        if let Some(l) = self.lossy.as_mut() {
            l.s_prev[i] = self.f_sum[i];
            l.g_cur[i] = l.g_next[i];
        }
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
        if let Some(l) = self.lossy.as_mut() {
            if !l.pm[i].is_empty() {
                l.g_next[i] = trace_prod(&l.pm[i], e, d);
            }
        }
    }
}

/// The eligible systems of largest `index` (ties to the lowest index; C of them on C
/// sub-channels), loops past their critical loss rate (an infinite index) first, oldest first.
pub fn choose_by_index(index: &[f64], view: &SlotView<'_>, out: &mut Vec<usize>) {
    if index.contains(&f64::INFINITY) {
        super::top_by_key(view.eligible, want(view), out, |i, j| {
            let (a, b) = (index[i], index[j]);
            if a == f64::INFINITY && b == f64::INFINITY {
                view.beta[i] > view.beta[j]
            } else {
                a > b || b.is_nan()
            }
        });
    } else {
        super::voi::top_largest(index, view.eligible, want(view), out);
    }
}

impl Schedule for Whittle {
    fn from_config(cfg: &SimConfig) -> Self {
        let flat = |f: fn(&SystemSpec) -> &Vec<f64>| -> Vec<f64> {
            cfg.systems
                .iter()
                .flat_map(|s| f(s).iter().copied())
                .collect()
        };
        let (a, w, q) = (flat(|s| &s.a), flat(|s| &s.w), flat(|s| &s.q));
        if cfg.scheduler.loss_aware {
            let p = cfg
                .systems
                .iter()
                .map(|s| cfg.channel.success_probability(cfg.d, s.gain))
                .collect();
            Whittle::with_success(cfg.d, a, w, q, p)
        } else {
            Whittle::new(cfg.d, a, w, q)
        }
    }

    fn choose(&mut self, view: &SlotView<'_>, _u: &mut dyn FnMut() -> f64, out: &mut Vec<usize>) {
        choose_by_index(&self.index, view, out);
    }

    fn update(&mut self, out: &Outcome<'_>) {
        for i in 0..self.index.len() {
            if out.beta[i] == 1.0 {
                self.reset(i);
            } else {
                self.advance(i);
                let h = out.beta[i];
                self.index[i] = match self.lossy_index(i, h) {
                    Some(x) => x,
                    None => h * self.f_next[i] - self.f_sum[i],
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scalar loop with linear cost f(h) = h (a = 1, w = 1, q = 1): W_p(h) = h (h + 2/p - 1) / 2,
    /// Kadota et al.'s index over p (module docs).
    #[test]
    fn lossy_index_is_kadotas_over_p_for_linear_age() {
        for &p in &[0.3, 0.7, 0.95] {
            let mut s = Whittle::with_success(1, vec![1.0], vec![1.0], vec![1.0], vec![p]);
            for h in 1..30 {
                let want = h as f64 * (h as f64 + 2.0 / p - 1.0) / 2.0;
                let got = s.index[0];
                assert!((got - want).abs() <= 1e-12 * want, "p {p} h {h}: {got} vs {want}");
                s.advance(0);
                s.index[0] = s.lossy_index(0, (h + 1) as f64).unwrap();
            }
        }
    }

    #[test]
    fn past_the_critical_loss_rate_the_index_is_infinite() {
        // a^2 (1 - p) = 1.21 * 0.9 > 1.
        let s = Whittle::with_success(1, vec![1.1], vec![1.0], vec![1.0], vec![0.1]);
        assert_eq!(s.index[0], f64::INFINITY);
        let s = Whittle::with_success(1, vec![1.1], vec![1.0], vec![1.0], vec![0.5]);
        assert!(s.index[0].is_finite());
        // p = 1: Tripathi and Modiano's index, the same bits as without success probabilities.
        let a = Whittle::with_success(1, vec![1.1], vec![0.3], vec![2.0], vec![1.0]);
        let b = Whittle::new(1, vec![1.1], vec![0.3], vec![2.0]);
        assert_eq!(a.index, b.index);
    }
}
