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
