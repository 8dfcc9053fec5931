//! Seeded random streams. A run's stream is derived from (seed, run index) only, so a result does
//! not depend on how runs are spread over threads or executors.

use crate::fastmath::{ln_positive, sin_cos_turns};

/// Box-Muller pairs computed per refill of the normal buffer.
const PAIRS: usize = 32;

/// xoshiro256++ with Box-Muller normals. Small, fast and fully specified here (the generator,
/// and the logarithm, sine and cosine of `fastmath`, not the platform's libm), so the stream is
/// the same on every platform and across dependency upgrades.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    /// Normals drawn ahead, handed out in order from `next`.
    normals: [f64; 2 * PAIRS],
    next: usize,
}

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// The stream of run `run` of an experiment seeded with `seed`.
    pub fn for_run(seed: u64, run: u64) -> Self {
        let mut sm = seed;
        let a = splitmix64(&mut sm);
        let mut st = a ^ run.wrapping_mul(0xD1B5_4A32_D192_ED03);
        let s = [
            splitmix64(&mut st),
            splitmix64(&mut st),
            splitmix64(&mut st),
            splitmix64(&mut st),
        ];
        Rng {
            s,
            normals: [0.0; 2 * PAIRS],
            next: 2 * PAIRS,
        }
    }

    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal draw. Normals come from Box-Muller pairs drawn 32 at a time: the
    /// uniforms (U1, U2) of pair i are the generator's outputs 2i and 2i + 1 after the previous
    /// refill, and the pair gives sqrt(-2 ln(1 - U1)) (cos, sin)(2 pi U2) in that order. A
    /// uniform drawn meanwhile (`uniform`) takes the generator's next output, after the block.
    #[inline]
    pub fn normal(&mut self) -> f64 {
        if self.next == self.normals.len() {
            self.refill();
        }
        let z = self.normals[self.next];
        self.next += 1;
        z
    }

    #[inline(never)]
    fn refill(&mut self) {
        let mut u1 = [0.0; PAIRS];
        let mut u2 = [0.0; PAIRS];
        for (a, b) in u1.iter_mut().zip(u2.iter_mut()) {
            // 1 - uniform() lies in (0, 1], so the log is finite.
            *a = 1.0 - self.uniform();
            *b = self.uniform();
        }
        box_muller(&u1, &u2, &mut self.normals);
        self.next = 0;
    }

    pub fn fill_normal(&mut self, out: &mut [f64]) {
        for v in out {
            *v = self.normal();
        }
    }
}

/// The Box-Muller transform of a block, compiled again for AVX2 and for AVX-512 and chosen at run
/// time (`simd::level_up_to`); Rust never fuses a * b + c, so every build gives the same bits (a
/// test checks it).
fn box_muller(u1: &[f64; PAIRS], u2: &[f64; PAIRS], out: &mut [f64; 2 * PAIRS]) {
    box_muller_on(
        crate::simd::level_up_to(crate::simd::Level::Avx512),
        u1,
        u2,
        out,
    );
}

/// `box_muller` on the build for `level` (the portable one where the CPU lacks it).
fn box_muller_on(
    level: crate::simd::Level,
    u1: &[f64; PAIRS],
    u2: &[f64; PAIRS],
    out: &mut [f64; 2 * PAIRS],
) {
    #[cfg(target_arch = "x86_64")]
    if level.available() {
        use crate::simd::Level;
        match level {
            // SAFETY: the CPU has the features (`available`).
            Level::Avx512 => return unsafe { box_muller_avx512(u1, u2, out) },
            Level::Avx2 => return unsafe { box_muller_avx2(u1, u2, out) },
            Level::Portable => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = level;
    box_muller_portable(u1, u2, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn box_muller_avx512(u1: &[f64; PAIRS], u2: &[f64; PAIRS], out: &mut [f64; 2 * PAIRS]) {
    box_muller_portable(u1, u2, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn box_muller_avx2(u1: &[f64; PAIRS], u2: &[f64; PAIRS], out: &mut [f64; 2 * PAIRS]) {
    box_muller_portable(u1, u2, out);
}

#[inline(always)]
fn box_muller_portable(u1: &[f64; PAIRS], u2: &[f64; PAIRS], out: &mut [f64; 2 * PAIRS]) {
    let mut r = [0.0; PAIRS];
    let mut s = [0.0; PAIRS];
    let mut c = [0.0; PAIRS];
    for i in 0..PAIRS {
        r[i] = (-2.0 * ln_positive(u1[i])).sqrt();
        (s[i], c[i]) = sin_cos_turns(u2[i]);
    }
    for i in 0..PAIRS {
        out[2 * i] = r[i] * c[i];
        out[2 * i + 1] = r[i] * s[i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_depend_on_seed_and_run_only() {
        let a: Vec<u64> = (0..4).map(|_| Rng::for_run(7, 3).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(Rng::for_run(7, 3).next_u64(), Rng::for_run(7, 4).next_u64());
        assert_ne!(Rng::for_run(7, 3).next_u64(), Rng::for_run(8, 3).next_u64());
    }

    #[test]
    fn normals_are_libm_box_muller_to_rounding() {
        // The same uniforms through libm's ln and sin_cos: the radius is at most
        // sqrt(2 ln 2^53) = 8.6 and each factor within a few ulp, so 1e-14 absolute bounds it.
        let mut r = Rng::for_run(3, 1);
        let mut g = Rng::for_run(3, 1);
        let mut worst = 0.0f64;
        for _ in 0..20_000 {
            let mut pairs = [0.0; 2 * PAIRS];
            for p in pairs.chunks_exact_mut(2) {
                let u1 = 1.0 - g.uniform();
                let u2 = g.uniform();
                let rad = (-2.0 * u1.ln()).sqrt();
                let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
                p[0] = rad * c;
                p[1] = rad * s;
            }
            for want in pairs {
                worst = worst.max((r.normal() - want).abs());
            }
        }
        assert!(worst <= 1e-14, "worst abs difference {worst}");
    }

    #[test]
    fn box_muller_dispatch_gives_the_portable_bits() {
        let mut g = Rng::for_run(9, 0);
        for _ in 0..2000 {
            let mut u1 = [0.0; PAIRS];
            let mut u2 = [0.0; PAIRS];
            for i in 0..PAIRS {
                u1[i] = 1.0 - g.uniform();
                u2[i] = g.uniform();
            }
            u1[0] = 1.0;
            u1[1] = 2f64.powi(-53);
            u2[2] = 0.0;
            let mut b = [0.0; 2 * PAIRS];
            box_muller_portable(&u1, &u2, &mut b);
            for level in [
                crate::simd::Level::Portable,
                crate::simd::Level::Avx2,
                crate::simd::Level::Avx512,
            ] {
                let mut a = [0.0; 2 * PAIRS];
                box_muller_on(level, &u1, &u2, &mut a);
                assert!(
                    a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{level:?}"
                );
            }
        }
    }

    #[test]
    fn normal_moments() {
        let mut r = Rng::for_run(1, 0);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        // 5 standard errors of the sample mean and variance.
        assert!(mean.abs() < 5.0 / (n as f64).sqrt());
        assert!((var - 1.0).abs() < 5.0 * (2.0 / n as f64).sqrt());
    }
}
