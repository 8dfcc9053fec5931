//! Reproducer of the opt-level-3 miscompile guarded in `lyapunov::dlyap_unchecked`.
//!
//! `cargo run --release -p tailcore --example o3_dlyap` (rustc 1.95.0, LLVM 22.1.2, the workspace's
//! release profile): the doubling, inlined into this loop, disagrees with the closed form in most
//! of the well-conditioned cases, and it is the doubling that is wrong (its residual
//! `Ac^T Z Ac - Z + Q` is O(1)). The exit status is 1 when the miscompile shows, 0 otherwise; the
//! bug depends on the code around the loop, so a toolchain or layout change can hide it.

use nalgebra::Matrix2;
use tailcore::lyapunov::{dlyap_doubling_inlinable, dlyap_fixed};

fn main() {
    let mut rng = tailcore::rng::Rng::for_run(21, 0);
    let mut bad = 0;
    for _ in 0..2000 {
        let ac = Matrix2::from_fn(|_, _| 0.8 * rng.normal());
        let g = Matrix2::from_fn(|_, _| rng.normal());
        let q = g * g.transpose() + Matrix2::identity() * 0.1;
        let Some(f) = dlyap_fixed(&ac, &q) else {
            continue;
        };
        if ac.norm() < 0.95 {
            let s = dlyap_doubling_inlinable(&ac, &q).expect("stable");
            if (f - s).norm() > 1e-12 * s.norm() {
                bad += 1;
                if bad == 1 {
                    println!("ac {ac:?}\nq {q:?}\nclosed {f:?}\ndoubling {s:?}");
                }
            }
        }
    }
    println!("mismatches {bad}");
    std::process::exit(i32::from(bad > 0));
}
