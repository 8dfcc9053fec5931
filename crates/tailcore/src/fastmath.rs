//! Branch-free elementary functions for the hot loops (the MLP's tanh, the periodic kernel's
//! exp). They compute every branch and select, so loops of them vectorize, and stay within a few
//! ulp of libm (tested against it); libm's versions branch on the argument and cost several times
//! more in the simulator's inner loop.

/// exp(y) for y <= 0 without branches (so a loop of it vectorizes), within 2 ulp of libm's:
/// y = k ln 2 + r with |r| <= ln 2 / 2 by the 1.5 * 2^52 rounding trick, exp(r) by its Taylor
/// polynomial to r^13 (truncation below 1e-17), and 2^k from the exponent bits. Below -708 (where
/// 2^k would leave the normal range) it returns 0 instead of a subnormal; NaN stays NaN.
#[inline(always)]
pub fn exp_neg(y: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const C: [f64; 14] = [
        1.0,
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5040.0,
        1.0 / 40320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let yc = y.max(-708.0);
    let t = yc * std::f64::consts::LOG2_E + MAGIC;
    let kf = t - MAGIC;
    let r = (yc - kf * LN2_HI) - kf * LN2_LO;
    let mut p = C[13];
    for c in C[..13].iter().rev() {
        p = p * r + c;
    }
    // The low bits of t hold k (two's complement, -1022 <= k <= 0): 2^k has exponent field k + 1023.
    let k = t.to_bits().wrapping_sub(MAGIC.to_bits()) as i64;
    let v = p * f64::from_bits(((k + 1023) as u64) << 52);
    if y >= -708.0 {
        v
    } else if y.is_nan() {
        y
    } else {
        0.0
    }
}

/// tanh(x) to a few ulp, without branches (Cephes' split): x + x^3 P(x^2) / Q(x^2) for
/// |x| < 0.625, else (1 - e) / (1 + e) with e = exp(-2|x|). Both halves are computed and one is
/// selected, so the MLP's loop over a layer vectorizes; libm's tanh (built on expm1, with
/// data-dependent branches) cost several times more, and the hidden units are the simulator's
/// most frequent transcendental call (every system acts every slot in V2..Full).
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    const P: [f64; 3] = [
        -9.643_991_794_250_523e-1,
        -9.928_772_310_019_186e1,
        -1.614_687_684_417_084_5e3,
    ];
    const Q: [f64; 3] = [
        1.128_116_784_916_329_3e2,
        2.235_488_390_601_004_6e3,
        4.844_063_053_251_255e3,
    ];
    let a = x.abs();
    let z = x * x;
    let p = (P[0] * z + P[1]) * z + P[2];
    let q = ((z + Q[0]) * z + Q[1]) * z + Q[2];
    let e = exp_neg(-2.0 * a.min(22.0));
    // One division serves both halves: the operands are selected first, and IEEE division of
    // the same operands gives the same bits, so this equals computing both quotients and
    // selecting (the divider is the loop's narrowest unit).
    // The large half's quotient takes x's sign from its numerator (IEEE division is exact in
    // sign) and is never zero (e < 1), so adding 0 to it leaves its bits.
    let is_small = a < 0.625;
    let num = if is_small {
        x * z * p
    } else {
        (1.0 - e).copysign(x)
    };
    let den = if is_small { q } else { 1.0 + e };
    let head = if is_small { x } else { 0.0 };
    // a == 0 keeps the sign of zero (x + x z P / Q would lose it); NaN fails both tests.
    let y = head + num / den;
    if a == 0.0 || a.is_nan() {
        x
    } else {
        y
    }
}

/// ln(x) for positive normal x (the Box-Muller radius takes it of 1 - U, in (0, 1]), without
/// branches, to within 1 ulp: fdlibm's `__ieee754_log` algorithm (x = 2^k m with m in
/// [sqrt(2)/2, sqrt(2)), ln m = f - f^2/2 + s (f^2/2 + R(s^2)), s = f / (2 + f)) with its
/// minimax coefficients, on the bits directly. Zero, negative, subnormal and non-finite inputs
/// are outside its domain (the caller never passes them).
#[inline(always)]
pub fn ln_positive(x: f64) -> f64 {
    const LN2_HI: f64 = 0.6931471803691238;
    const LN2_LO: f64 = 1.9082149292705877e-10;
    const LG: [f64; 7] = [
        0.6666666666666735,
        0.3999999999940942,
        0.2857142874366239,
        0.22222198432149784,
        0.1818357216161805,
        0.15313837699209373,
        0.14798198605116586,
    ];
    const TWO52: f64 = 4_503_599_627_370_496.0;
    let bits = x.to_bits();
    let hi = bits >> 32;
    let frac_hi = hi & 0x000f_ffff;
    // Set when the mantissa is >= sqrt(2): then m = mantissa / 2 and k one larger.
    let up = (frac_hi + 0x95f64) & 0x0010_0000;
    let m = f64::from_bits(((frac_hi | (up ^ 0x3ff0_0000)) << 32) | (bits & 0xffff_ffff));
    // k + 1023 as an integer below 2^52, turned into a double exactly by the 2^52 trick.
    let biased = (hi >> 20) + (up >> 20);
    let k = (f64::from_bits(TWO52.to_bits() | biased) - TWO52) - 1023.0;
    let f = m - 1.0;
    let sv = f / (2.0 + f);
    let z = sv * sv;
    let w = z * z;
    let t1 = w * (LG[1] + w * (LG[3] + w * LG[5]));
    let t2 = z * (LG[0] + w * (LG[2] + w * (LG[4] + w * LG[6])));
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    k * LN2_HI - ((hfsq - (sv * (hfsq + r) + k * LN2_LO)) - f)
}

/// (sin 2 pi u, cos 2 pi u) for 0 <= u < 1 (the Box-Muller angle), without branches, each within
/// 1e-15 of libm's `sin_cos(2 pi u)`. The reduction is exact in turns: n = round(4u) and
/// r = u - n/4 in [-1/8, 1/8] (no rounding: u and n/4 are multiples of 2^-53); then fdlibm's
/// `__kernel_sin` / `__kernel_cos` minimax polynomials at 2 pi r and the quadrant n mod 4 picks
/// and signs them. Valid for |u| < 2^50.
#[inline(always)]
pub fn sin_cos_turns(u: f64) -> (f64, f64) {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    const S: [f64; 6] = [
        -0.16666666666666632,
        0.00833333333332249,
        -0.0001984126982985795,
        2.7557313707070068e-06,
        -2.5050760253406863e-08,
        1.58969099521155e-10,
    ];
    const C: [f64; 6] = [
        0.0416666666666666,
        -0.001388888888887411,
        2.480158728947673e-05,
        -2.7557314351390663e-07,
        2.087572321298175e-09,
        -1.1359647557788195e-11,
    ];
    let t = 4.0 * u + MAGIC;
    let n = t - MAGIC;
    let q = t.to_bits().wrapping_sub(MAGIC.to_bits()) & 3;
    let r = u - 0.25 * n;
    let x = r * std::f64::consts::TAU;
    let z = x * x;
    let v = z * x;
    let sp = S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])));
    let sin_x = x + v * (S[0] + z * sp);
    let cp = z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5])))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let cos_x = w + (((1.0 - w) - hz) + z * cp);
    // sin(n pi/2 + x), cos(n pi/2 + x) for n mod 4 = 0, 1, 2, 3: (s, c), (c, -s), (-s, -c), (-c, s).
    let odd = q & 1 == 1;
    let (a, b) = if odd { (cos_x, sin_x) } else { (sin_x, cos_x) };
    let sin_neg = q & 2 == 2;
    let cos_neg = (q ^ (q >> 1)) & 1 == 1;
    (if sin_neg { -a } else { a }, if cos_neg { -b } else { b })
}

/// erfc by the Chebyshev fit of Numerical Recipes (`erfcc`, fractional error below 1.2e-7 for
/// every x; the value of information's tail moments and the channel's success probability).
/// Written out (libm's exp only) so that the reference computes the same bits.
pub fn erfc(x: f64) -> f64 {
    erfc_with(x, f64::exp)
}

/// `erfc` with the exponential `exp` (libm's for `erfc`; `exp_neg` for the value of information's
/// batched tail moments, whose exponent is at most 3e-8: at x = 0 the fit's coefficients sum to
/// 1.26551226, where exp_neg's reduction still holds with k = 0). The sign's branch is a select.
#[inline(always)]
pub fn erfc_with(x: f64, exp: impl Fn(f64) -> f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * exp(poly);
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulp_error(got: f64, want: f64) -> f64 {
        if want == 0.0 {
            got.abs() / f64::MIN_POSITIVE
        } else {
            ((got - want) / want).abs() / f64::EPSILON
        }
    }

    #[test]
    fn exp_neg_is_within_two_ulp_of_libm() {
        let mut worst = 0.0f64;
        for i in 0..=708_000 {
            let y = -(i as f64) * 1e-3;
            worst = worst.max(ulp_error(exp_neg(y), y.exp()));
        }
        for i in 0..2000 {
            let y = -(10f64.powf(-300.0 + 0.15 * i as f64));
            worst = worst.max(ulp_error(exp_neg(y), y.exp()));
        }
        eprintln!("exp_neg worst error {worst} eps");
        assert!(worst <= 2.0, "worst error {worst} eps");
        assert_eq!((exp_neg(0.0), exp_neg(-0.0)), (1.0, 1.0));
        assert_eq!((exp_neg(-709.0), exp_neg(f64::NEG_INFINITY)), (0.0, 0.0));
        assert!(exp_neg(f64::NAN).is_nan());
    }

    #[test]
    fn ln_positive_is_within_one_ulp_of_libm() {
        let mut worst = 0.0f64;
        let mut check = |x: f64| {
            let (got, want) = (ln_positive(x), x.ln());
            let err = if want == 0.0 {
                got.abs() / f64::EPSILON
            } else {
                ((got - want) / want).abs() / f64::EPSILON
            };
            worst = worst.max(err);
        };
        // Every Box-Muller argument 1 - U is j 2^-53, j = 1 ..= 2^53: dense near 1, the extremes,
        // and log-spaced down to the smallest; then other normal numbers.
        let step = 2f64.powi(-53);
        for j in 1..=200_000u64 {
            check(j as f64 * step);
            check(1.0 - (j - 1) as f64 * step);
        }
        for i in 0..=1_000_000u64 {
            check(1e-6 + i as f64 * (1.0 - 1e-6) / 1e6);
        }
        for i in 0..4000 {
            check(2f64.powf(-1021.0 + 0.5 * i as f64));
        }
        for x in [
            f64::MIN_POSITIVE,
            0.5,
            2.0f64.sqrt() / 2.0,
            2.0f64.sqrt(),
            f64::MAX,
        ] {
            check(x);
        }
        eprintln!("ln worst error {worst} eps");
        assert!(worst <= 1.0, "worst error {worst} eps");
        assert_eq!(ln_positive(1.0).to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn sin_cos_turns_matches_libm() {
        // Against libm at the rounded angle fl(2 pi u): that rounding alone moves the value by up
        // to half an ulp of an angle below 2 pi (4.4e-16), so the bound is 1e-15 absolute; near
        // the zeros the exact reduction in turns is the more accurate of the two.
        let mut worst = 0.0f64;
        let step = 2f64.powi(-53);
        let mut check = |u: f64| {
            let (s, c) = sin_cos_turns(u);
            let (ws, wc) = (std::f64::consts::TAU * u).sin_cos();
            worst = worst.max((s - ws).abs()).max((c - wc).abs());
            assert!(s.abs() <= 1.0 && c.abs() <= 1.0);
        };
        for i in 0..2_000_000u64 {
            check(i as f64 / 2e6);
        }
        for j in 0..100_000u64 {
            for base in [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0] {
                let u: f64 = base - 5e4 * step + j as f64 * step;
                if (0.0..1.0).contains(&u) {
                    check(u);
                }
            }
        }
        eprintln!("sin_cos_turns worst abs error {worst}");
        assert!(worst <= 1e-15, "worst abs error {worst}");
        assert_eq!(sin_cos_turns(0.0), (0.0, 1.0));
        assert_eq!(sin_cos_turns(0.25), (1.0, 0.0));
        assert_eq!(sin_cos_turns(0.5).1, -1.0);
        // Quarter turns are exact (libm's sin(fl(pi)) is 1.2e-16, not 0).
        assert_eq!(sin_cos_turns(0.5).0.abs(), 0.0);
    }

    #[test]
    fn tanh_is_within_three_ulp_of_libm() {
        let mut worst = 0.0f64;
        let mut check = |x: f64| {
            let (got, want) = (tanh(x), x.tanh());
            let err = if want == 0.0 {
                (got - want).abs()
            } else {
                ((got - want) / want).abs() / f64::EPSILON
            };
            worst = worst.max(err);
        };
        for i in -200_000..=200_000 {
            check(i as f64 * 1.3e-4);
        }
        for i in 0..2000 {
            let x = 10f64.powf(-300.0 + 0.15 * i as f64);
            check(x);
            check(-x);
        }
        eprintln!("tanh worst error {worst} eps");
        assert!(worst <= 3.0, "worst error {worst} eps");
        assert_eq!(tanh(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!((tanh(f64::INFINITY), tanh(f64::NEG_INFINITY)), (1.0, -1.0));
        assert_eq!((tanh(1e300), tanh(-30.0)), (1.0, -1.0));
        assert!(tanh(f64::NAN).is_nan());
    }
}
