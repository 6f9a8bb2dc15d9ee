//! Branch-free `sin_cos` for the modulation's inner loop.
//!
//! `std`'s `sin_cos` is a libm call per angle, which dominates modulating a batch of candidate
//! trajectories (4 angles per step). These kernels reduce by Cody–Waite with a three-part π/2,
//! round with the 1.5·2^p trick instead of `round()` (a libm call on baseline x86-64),
//! evaluate Taylor polynomials on |r| ≤ π/4 and pick the quadrant by bit masks: no branches
//! per lane, so four angles at a
//! time vectorise. Error against `std`: ≤ 1e-15 (f64) and ≤ 2e-7 (f32) absolute; angles
//! outside the reduction's exact range (or NaN) fall back to `std`.

use std::f64::consts::{FRAC_2_PI, FRAC_PI_2};

/// π/2 with its low 21 mantissa bits cleared: `k · P1` is exact for |k| < 2^21.
const P1_64: f64 = f64::from_bits(FRAC_PI_2.to_bits() & !((1_u64 << 21) - 1));
const P2_64: f64 = FRAC_PI_2 - P1_64;
/// π/2 − fl(π/2), the part of π/2 below f64 precision (= `cos(fl(π/2))`).
const P3_64: f64 = 6.123_233_995_736_766e-17;
/// Adding and subtracting 1.5·2^52 rounds to the nearest integer (ties to even).
const ROUND_64: f64 = 6_755_399_441_055_744.0;
const LIMIT_64: f64 = 1.0e6;

const fn clear_low_bits_32(x: f32, bits: u32) -> f32 {
    f32::from_bits(x.to_bits() & !((1_u32 << bits) - 1))
}
const P1_32: f32 = clear_low_bits_32(FRAC_PI_2 as f32, 12);
const P2_32: f32 = clear_low_bits_32((FRAC_PI_2 - P1_32 as f64) as f32, 12);
const P3_32: f32 = (FRAC_PI_2 - P1_32 as f64 - P2_32 as f64) as f32;
const ROUND_32: f32 = 12_582_912.0;
const LIMIT_32: f32 = 1.0e3;

/// `sin(r + qπ/2)`, `cos(r + qπ/2)` from `sin r`, `cos r` by bit operations (a swap mask and
/// sign-bit flips), so the compiler keeps the lanes in vector registers.
#[inline(always)]
fn quadrant_select_f64(q: u64, s: f64, c: f64) -> (f64, f64) {
    let swap = 0_u64.wrapping_sub(q & 1);
    let (sb, cb) = (s.to_bits(), c.to_bits());
    let a = (sb & !swap) | (cb & swap);
    let b = (cb & !swap) | (sb & swap);
    (
        f64::from_bits(a ^ ((q & 2) << 62)),
        f64::from_bits(b ^ (((q + 1) & 2) << 62)),
    )
}

#[inline(always)]
fn quadrant_select_f32(q: u32, s: f32, c: f32) -> (f32, f32) {
    let swap = 0_u32.wrapping_sub(q & 1);
    let (sb, cb) = (s.to_bits(), c.to_bits());
    let a = (sb & !swap) | (cb & swap);
    let b = (cb & !swap) | (sb & swap);
    (
        f32::from_bits(a ^ ((q & 2) << 30)),
        f32::from_bits(b ^ (((q + 1) & 2) << 30)),
    )
}

/// Branch-free core for |x| < `LIMIT_64` (callers fix up other lanes).
#[inline(always)]
fn kernel_f64(x: f64) -> (f64, f64) {
    // Not `mul_add`: without the fma target feature it is a slow libm call.
    let shifted = x * FRAC_2_PI + ROUND_64;
    let k = shifted - ROUND_64;
    let q = shifted.to_bits() & 3;
    let r = ((x - k * P1_64) - k * P2_64) - k * P3_64;
    let r2 = r * r;
    let s = r + r
        * r2
        * (-1.0 / 6.0
            + r2 * (1.0 / 120.0
                + r2 * (-1.0 / 5_040.0
                    + r2 * (1.0 / 362_880.0
                        + r2 * (-1.0 / 39_916_800.0
                            + r2 * (1.0 / 6_227_020_800.0 + r2 * (-1.0 / 1_307_674_368_000.0)))))));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0
                    + r2 * (1.0 / 40_320.0
                        + r2 * (-1.0 / 3_628_800.0
                            + r2 * (1.0 / 479_001_600.0
                                + r2 * (-1.0 / 87_178_291_200.0
                                    + r2 * (1.0 / 20_922_789_888_000.0))))))));
    quadrant_select_f64(q, s, c)
}

/// Branch-free core for |x| < `LIMIT_32` (callers fix up other lanes).
#[inline(always)]
fn kernel_f32(x: f32) -> (f32, f32) {
    let shifted = x * (FRAC_2_PI as f32) + ROUND_32;
    let k = shifted - ROUND_32;
    let q = shifted.to_bits() & 3;
    let r = ((x - k * P1_32) - k * P2_32) - k * P3_32;
    let r2 = r * r;
    let s = r + r
        * r2
        * (-1.0 / 6.0 + r2 * (1.0 / 120.0 + r2 * (-1.0 / 5_040.0 + r2 * (1.0 / 362_880.0))));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0 + r2 * (1.0 / 40_320.0 + r2 * (-1.0 / 3_628_800.0)))));
    quadrant_select_f32(q, s, c)
}

macro_rules! sin_cos_kernels {
    ($t:ty, $kernel:ident, $limit:ident, $four:ident, $slice:ident) => {
        #[doc = concat!("`(sin x, cos x)` for four ", stringify!($t), " angles.")]
        #[inline(always)]
        pub fn $four(x: [$t; 4]) -> ([$t; 4], [$t; 4]) {
            if x.iter().any(|v| v.is_nan() || v.abs() >= $limit) {
                let pairs = x.map(<$t>::sin_cos);
                return (pairs.map(|p| p.0), pairs.map(|p| p.1));
            }
            let mut sin = [0.0; 4];
            let mut cos = [0.0; 4];
            for i in 0..4 {
                (sin[i], cos[i]) = $kernel(x[i]);
            }
            (sin, cos)
        }

        #[doc = concat!("`sin`, `cos` of a slice of ", stringify!($t), " angles into `sin`, `cos` (same lengths).")]
        #[inline(always)]
        pub fn $slice(x: &[$t], sin: &mut [$t], cos: &mut [$t]) {
            // One vectorisable pass, then a scalar fix-up of the rare out-of-range lanes.
            for ((&xi, si), ci) in x.iter().zip(sin.iter_mut()).zip(cos.iter_mut()) {
                (*si, *ci) = $kernel(xi);
            }
            for ((&xi, si), ci) in x.iter().zip(sin.iter_mut()).zip(cos.iter_mut()) {
                if xi.is_nan() || xi.abs() >= $limit {
                    (*si, *ci) = xi.sin_cos();
                }
            }
        }
    };
}

sin_cos_kernels!(f64, kernel_f64, LIMIT_64, sin_cos4_f64, sin_cos_slice_f64);
sin_cos_kernels!(f32, kernel_f32, LIMIT_32, sin_cos4_f32, sin_cos_slice_f32);

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn constants_split_pi_over_2() {
        assert_eq!(P1_64 + P2_64, FRAC_PI_2);
        assert!((FRAC_PI_2.cos() - P3_64).abs() < 1e-30);
        assert_eq!(P1_64.to_bits() & ((1 << 21) - 1), 0);
        let sum32 = f64::from(P1_32) + f64::from(P2_32) + f64::from(P3_32);
        assert!((sum32 - FRAC_PI_2).abs() < 1e-14);
    }

    #[test]
    fn quadrant_boundaries_and_special_values() {
        let xs = [
            0.0,
            -0.0,
            FRAC_PI_2,
            -FRAC_PI_2,
            std::f64::consts::PI,
            3.0 * FRAC_PI_2,
        ];
        for x in xs {
            let (s, c) = sin_cos4_f64([x; 4]);
            assert!(
                (s[0] - x.sin()).abs() < 1e-15 && (c[0] - x.cos()).abs() < 1e-15,
                "{x}"
            );
        }
        let (s, c) = sin_cos4_f64([f64::NAN, 1e300, -1e7, 2.0]);
        assert!(s[0].is_nan() && c[0].is_nan());
        assert_eq!((s[1], c[1]), 1e300_f64.sin_cos());
        assert!((s[3] - 2.0_f64.sin()).abs() < 1e-15);
    }

    #[test]
    fn slices_match_four_at_a_time() {
        let x: Vec<f64> = (0..37)
            .map(|i| f64::from(i) * 0.37 - 6.0)
            .chain([1e9, f64::NAN])
            .collect();
        let (mut s, mut c) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        sin_cos_slice_f64(&x, &mut s, &mut c);
        for i in 0..x.len() {
            let (es, ec) = x[i].sin_cos();
            assert!(
                (s[i] - es).abs() <= 1e-15 || (s[i].is_nan() && es.is_nan()),
                "{}",
                x[i]
            );
            assert!(
                (c[i] - ec).abs() <= 1e-15 || (c[i].is_nan() && ec.is_nan()),
                "{}",
                x[i]
            );
        }
        let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let (mut s, mut c) = (vec![0.0_f32; x.len()], vec![0.0_f32; x.len()]);
        sin_cos_slice_f32(&x32, &mut s, &mut c);
        for i in 0..x.len() - 2 {
            assert!((s[i] - x32[i].sin()).abs() <= 2e-7 && (c[i] - x32[i].cos()).abs() <= 2e-7);
        }
        assert_eq!(s[x.len() - 2], 1e9_f32.sin());
    }

    proptest! {
        #[test]
        fn f64_matches_std(x in prop::array::uniform4(-1.0e6_f64..1.0e6), small in prop::array::uniform4(-7.0_f64..7.0)) {
            for v in [x, small] {
                let (s, c) = sin_cos4_f64(v);
                for i in 0..4 {
                    prop_assert!((s[i] - v[i].sin()).abs() <= 1e-15, "sin {}", v[i]);
                    prop_assert!((c[i] - v[i].cos()).abs() <= 1e-15, "cos {}", v[i]);
                }
            }
        }

        #[test]
        fn f32_matches_std(x in prop::array::uniform4(-1.0e3_f32..1.0e3), small in prop::array::uniform4(-7.0_f32..7.0)) {
            for v in [x, small] {
                let (s, c) = sin_cos4_f32(v);
                for i in 0..4 {
                    let exact = f64::from(v[i]).sin_cos();
                    prop_assert!((f64::from(s[i]) - exact.0).abs() <= 2e-7, "sin {}", v[i]);
                    prop_assert!((f64::from(c[i]) - exact.1).abs() <= 2e-7, "cos {}", v[i]);
                }
            }
        }
    }
}
