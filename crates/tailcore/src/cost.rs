//! The stage costs of eq. (7)-(8): the stability cost x^T Q x f with a tail indicator f, and the
//! control cost u^T Y u.

use crate::config::TailKind;
use nalgebra::{SMatrix, SVector};

/// Stage cost of eq. (7): (x^T Q x f, u^T Y u) with the tail indicator f of `tail`
/// (eta = 0 with `TailKind::Any` gives the classic LQR cost).
#[inline]
pub fn stage_cost<const D: usize, const N: usize>(
    x: &SVector<f64, D>,
    u: &SVector<f64, N>,
    q: &SMatrix<f64, D, D>,
    y: &SMatrix<f64, N, N>,
    eta: &[f64],
    kind: TailKind,
) -> (f64, f64) {
    let tail = match kind {
        TailKind::Any => x.iter().zip(eta).any(|(xi, e)| xi.abs() > *e),
        TailKind::Position => x[0].abs() > eta[0],
        TailKind::Directional => {
            let (p, v) = (x[0], x[1]);
            let toward = if p < 0.0 {
                (0.0..=eta[1]).contains(&v)
            } else {
                (-eta[1]..=0.0).contains(&v)
            };
            !(p.abs() <= eta[0] && toward)
        }
    };
    let stab = if tail { x.dot(&(q * x)) } else { 0.0 };
    (stab, u.dot(&(y * u)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tail_indicators() {
        let q = SMatrix::<f64, 2, 2>::identity();
        let y = SMatrix::<f64, 1, 1>::identity();
        let u = SVector::<f64, 1>::zeros();
        let eta = [0.1, 0.1];
        let f = |x: [f64; 2], k: TailKind| {
            stage_cost(&SVector::<f64, 2>::from(x), &u, &q, &y, &eta, k).0 > 0.0
        };
        // Inside the position band, velocity pointing back to the origin: no tail cost.
        assert!(!f([-0.05, 0.05], TailKind::Directional));
        assert!(!f([0.05, -0.05], TailKind::Directional));
        // Same position, velocity pointing away: charged by the directional indicator only.
        assert!(f([-0.05, -0.05], TailKind::Directional));
        assert!(!f([-0.05, -0.05], TailKind::Any));
        // Velocity outside the band: charged by `any`, not by `position`.
        assert!(f([0.05, 0.5], TailKind::Any));
        assert!(!f([0.05, 0.5], TailKind::Position));
        assert!(f([0.5, 0.0], TailKind::Position));
    }
}
