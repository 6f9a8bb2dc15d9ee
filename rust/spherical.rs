//! Twist ↔ spherical coordinates (paper eq. 8 and 11).
//!
//! A twist is `[V_x, V_y, V_z, W_x, W_y, W_z]` (m/s, rad/s). Its spherical form is
//! `[ρ_v, θ_v, φ_v, ρ_w, θ_w, φ_w]`: for each 3-vector `(x, y, z)`,
//!
//! * `ρ = ‖(x, y, z)‖` (speed, m/s or rad/s),
//! * `θ = atan2(y, x)` ∈ [−π, π] (azimuth, rad; −π only for `y = −0.0`, `x < 0` or `x = −0.0`,
//!   as IEEE's atan2 gives for signed zeros),
//! * `φ = arccos(z / ρ)` ∈ [0, π] (inclination from +z, rad).
//!
//! `φ` is computed as `atan2(√(x² + y²), z)`, which equals `arccos(z / ρ)` but stays accurate
//! near the poles, where `arccos` loses half the digits.
//!
//! **Convention at ρ = 0** (a zero linear or angular velocity): `θ = 0`, `φ = 0`, so the map is
//! defined and finite everywhere, and `(0, θ, φ)` maps back to the zero vector for any angles.
//! On the z axis (`x = y = 0`, `ρ > 0`) `θ = atan2(y, x)` as IEEE defines it for signed zeros.
//!
//! The inverse accepts any `ρ`, including negative values (which point the other way): the
//! modulation adds unconstrained residuals to `ρ`, and the map stays smooth through zero.

use crate::error::{Result, SlipMpcError, ensure_finite, ensure_rows};
use crate::{Real, TWIST_DIM};

/// `(x, y, z)` → `(ρ, θ, φ)` with the crate's convention at ρ = 0.
#[inline(always)]
pub fn vector_to_spherical<T: Real>(x: T, y: T, z: T) -> (T, T, T) {
    // Scale by the largest component so that squares neither underflow (|v| < 1e-154 in
    // f64) nor overflow.
    let abs = |v: T| if v < T::ZERO { -v } else { v };
    let mut scale = abs(x);
    for v in [abs(y), abs(z)] {
        if v > scale {
            scale = v;
        }
    }
    if scale == T::ZERO {
        return (T::ZERO, T::ZERO, T::ZERO);
    }
    let (xs, ys, zs) = (x / scale, y / scale, z / scale);
    let rho_xy_sq = xs * xs + ys * ys;
    let rho = scale * (rho_xy_sq + zs * zs).sqrt();
    let theta = y.atan2(x);
    let phi = rho_xy_sq.sqrt().atan2(zs);
    (rho, theta, phi)
}

/// `(ρ, θ, φ)` → `(x, y, z)`.
#[inline(always)]
pub fn spherical_to_vector<T: Real>(rho: T, theta: T, phi: T) -> (T, T, T) {
    let (sin_theta, cos_theta) = theta.sin_cos();
    let (sin_phi, cos_phi) = phi.sin_cos();
    let r_xy = rho * sin_phi;
    (r_xy * cos_theta, r_xy * sin_theta, rho * cos_phi)
}

/// One twist `[V_x, V_y, V_z, W_x, W_y, W_z]` → `[ρ_v, θ_v, φ_v, ρ_w, θ_w, φ_w]`.
#[inline(always)]
pub fn twist_to_spherical<T: Real>(twist: &[T; 6]) -> [T; 6] {
    let (rv, tv, pv) = vector_to_spherical(twist[0], twist[1], twist[2]);
    let (rw, tw, pw) = vector_to_spherical(twist[3], twist[4], twist[5]);
    [rv, tv, pv, rw, tw, pw]
}

/// One spherical twist `[ρ_v, θ_v, φ_v, ρ_w, θ_w, φ_w]` → `[V_x, V_y, V_z, W_x, W_y, W_z]`.
#[inline(always)]
pub fn spherical_to_twist<T: Real>(s: &[T; 6]) -> [T; 6] {
    // The four angles go through one branch-free sin_cos (the hot path of modulation).
    let (sin, cos) = T::sin_cos4([s[1], s[2], s[4], s[5]]);
    let rv_xy = s[0] * sin[1];
    let rw_xy = s[3] * sin[3];
    [
        rv_xy * cos[0],
        rv_xy * sin[0],
        s[0] * cos[1],
        rw_xy * cos[2],
        rw_xy * sin[2],
        s[3] * cos[3],
    ]
}

fn map_rows<T: Real>(
    what: &str,
    input: &[T],
    out: &mut [T],
    f: impl Fn(&[T; 6]) -> [T; 6],
) -> Result<()> {
    ensure_rows(what, input.len(), TWIST_DIM)?;
    // A NaN next to zeros would map to a zero vector without a trace.
    ensure_finite(what, input)?;
    if out.len() != input.len() {
        return Err(SlipMpcError::shape(
            "output buffer",
            format!("{} values (same as {what})", input.len()),
            format!("{} values", out.len()),
        ));
    }
    for (index, (src, dst)) in input
        .chunks_exact(TWIST_DIM)
        .zip(out.chunks_exact_mut(TWIST_DIM))
        .enumerate()
    {
        let row: &[T; 6] = src
            .try_into()
            .map_err(|_| SlipMpcError::shape(what, "rows of 6", "a short row"))?;
        let mapped = f(row);
        // Finite in, infinite out: ρ = ‖(x, y, z)‖ of components near the type's largest
        // value overflows (then ρ · sin φ · cos θ is NaN on the way back).
        if !mapped.iter().all(|v| v.is_finite()) {
            return Err(overflow(what, index, row));
        }
        dst.copy_from_slice(&mapped);
    }
    Ok(())
}

/// The error for a row of `what` whose image is not finite in `T`.
pub(crate) fn overflow<T: Real>(what: &str, row: usize, values: &[T]) -> SlipMpcError {
    let shown: Vec<String> = values
        .iter()
        .map(|&v| crate::error::show_number(v))
        .collect();
    SlipMpcError::parameter(
        what,
        format!(
            "each row's image must be finite in {}: the norm of each 3-vector must stay within \
             its range",
            std::any::type_name::<T>()
        ),
        format!("row {row} = [{}], whose image overflows", shown.join(", ")),
    )
}

/// Batch [`twist_to_spherical`] over a row-major buffer of twists (`[N, 6]`, `[N, c, 6]`, …).
///
/// `out` must have the same length as `twists`, a multiple of 6.
pub fn twists_to_spherical<T: Real>(twists: &[T], out: &mut [T]) -> Result<()> {
    map_rows("twists", twists, out, twist_to_spherical)
}

/// Batch [`spherical_to_twist`] over a row-major buffer (`[N, 6]`, `[N, c, 6]`, …).
pub fn spherical_to_twists<T: Real>(spherical: &[T], out: &mut [T]) -> Result<()> {
    map_rows("spherical twists", spherical, out, spherical_to_twist)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn known_values() {
        let s = twist_to_spherical(&[1.0, 0.0, 0.0, 0.0, 0.0, 2.0]);
        assert_eq!(s, [1.0, 0.0, FRAC_PI_2, 2.0, 0.0, 0.0]);
        let s = twist_to_spherical(&[0.0, -3.0, 0.0, 0.0, 0.0, -1.0]);
        assert_relative_eq!(s[0], 3.0);
        assert_relative_eq!(s[1], -FRAC_PI_2);
        assert_relative_eq!(s[2], FRAC_PI_2);
        assert_relative_eq!(s[5], PI);
        // φ equals arccos(z/ρ) away from the poles.
        let s = twist_to_spherical(&[0.3, -0.4, 1.2, 0.0, 0.0, 0.0]);
        let rho = (0.09_f64 + 0.16 + 1.44).sqrt();
        assert_relative_eq!(s[2], (1.2 / rho).acos(), epsilon = 1e-15);
    }

    #[test]
    fn zero_vectors_follow_the_convention() {
        let s = twist_to_spherical(&[0.0_f64; 6]);
        assert_eq!(s, [0.0; 6]);
        let s = twist_to_spherical(&[-0.0_f64, -0.0, 0.0, 0.0, -0.0, -0.0]);
        assert_eq!(s, [0.0; 6]);
        // Any angles with ρ = 0 map back to the zero vector.
        let x = spherical_to_twist(&[0.0_f64, 2.0, -1.0, 0.0, 17.0, 3.0]);
        assert!(x.iter().all(|v| v.abs() == 0.0));
    }

    #[test]
    fn overflowing_rows_are_errors_not_infinities() {
        // Finite components whose norm is not: ρ was inf and the way back NaN.
        let mut out = [0.0_f32; 12];
        let mut x = [0.0_f32; 12];
        x[6] = 3e38;
        x[7] = 3e38;
        let e = twists_to_spherical(&x, &mut out);
        assert!(
            matches!(&e, Err(SlipMpcError::InvalidParameter { got, .. }) if got.starts_with("row 1 = [3e38, 3e38, 0")),
            "{e:?}"
        );
        let mut out = [0.0_f64; 6];
        assert!(twists_to_spherical(&[1.5e308, 1.5e308, 0.0, 0.0, 0.0, 0.0], &mut out).is_err());
        // The largest components whose norm fits still map, and back.
        let big = [1.9e38_f32, 1.9e38, 0.0, -1e38, 0.0, 1e38];
        assert!(twists_to_spherical(&big, &mut [0.0; 6]).is_ok());
    }

    #[test]
    fn batch_rejects_ragged_buffers() {
        let mut out = [0.0; 7];
        assert!(matches!(
            twists_to_spherical(&[0.0_f64; 7], &mut out),
            Err(SlipMpcError::Shape { .. })
        ));
        let mut out = [0.0; 6];
        assert!(twists_to_spherical(&[0.0_f64; 12], &mut out).is_err());
    }

    fn twist_strategy() -> impl Strategy<Value = [f64; 6]> {
        prop::array::uniform6(-5.0_f64..5.0)
    }

    fn norm3(v: &[f64]) -> f64 {
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
    }

    proptest! {
        #[test]
        fn round_trip_is_exact_to_1e_12(x in twist_strategy()) {
            prop_assume!(norm3(&x[..3]) > 1e-6 && norm3(&x[3..]) > 1e-6);
            let back = spherical_to_twist(&twist_to_spherical(&x));
            for (a, b) in x.iter().zip(back.iter()) {
                prop_assert!((a - b).abs() <= 1e-12, "{x:?} -> {back:?}");
            }
        }

        #[test]
        fn round_trip_near_the_poles(z in -5.0_f64..5.0, eps in -1e-9_f64..1e-9) {
            prop_assume!(z.abs() > 1e-3);
            let x = [eps, -eps, z, eps, eps, -z];
            let back = spherical_to_twist(&twist_to_spherical(&x));
            for (a, b) in x.iter().zip(back.iter()) {
                prop_assert!((a - b).abs() <= 1e-12);
            }
        }

        #[test]
        fn tiny_and_huge_vectors_round_trip(x in prop::array::uniform6(-1.0_f64..1.0), exp in prop::sample::select(vec![-300_i32, -160, -100, 100, 150, 300])) {
            let scale = 10f64.powi(exp);
            let v = x.map(|c| c * scale);
            prop_assume!(norm3(&x[..3]) > 1e-3 && norm3(&x[3..]) > 1e-3);
            let back = spherical_to_twist(&twist_to_spherical(&v));
            for (a, b) in v.iter().zip(back.iter()) {
                prop_assert!((a - b).abs() <= 1e-12 * scale, "{v:?} -> {back:?}");
            }
        }

        #[test]
        fn angles_are_in_range_and_finite(x in prop::array::uniform6(-1e3_f64..1e3)) {
            let s = twist_to_spherical(&x);
            prop_assert!(s.iter().all(|v| v.is_finite()));
            for base in [0, 3] {
                prop_assert!(s[base] >= 0.0);
                prop_assert!((-PI..=PI).contains(&s[base + 1]));
                prop_assert!((0.0..=PI).contains(&s[base + 2]));
            }
        }

        #[test]
        fn finite_at_rho_zero(v in prop::array::uniform3(-2.0_f64..2.0), linear_zero in any::<bool>()) {
            let x = if linear_zero { [0.0, 0.0, 0.0, v[0], v[1], v[2]] } else { [v[0], v[1], v[2], 0.0, 0.0, 0.0] };
            let s = twist_to_spherical(&x);
            prop_assert!(s.iter().all(|c| c.is_finite()));
            let back = spherical_to_twist(&s);
            prop_assert!(back.iter().all(|c| c.is_finite()));
            for (a, b) in x.iter().zip(back.iter()) {
                prop_assert!((a - b).abs() <= 1e-12);
            }
        }

        #[test]
        fn inverse_is_finite_for_any_finite_input(s in prop::array::uniform6(-1e3_f64..1e3)) {
            prop_assert!(spherical_to_twist(&s).iter().all(|v| v.is_finite()));
        }

        #[test]
        fn any_finite_f32_input_maps_or_is_an_error(
            x in prop::array::uniform6(prop::num::f32::NORMAL | prop::num::f32::SUBNORMAL | prop::num::f32::ZERO),
        ) {
            // Every finite input, from denormals to 3.4e38: a finite image or an error, never
            // an infinity or NaN in the output.
            let mut s = [0.0_f32; 6];
            if twists_to_spherical(&x, &mut s).is_ok() {
                prop_assert!(s.iter().all(|v| v.is_finite()));
                let mut back = [0.0_f32; 6];
                if spherical_to_twists(&s, &mut back).is_ok() {
                    prop_assert!(back.iter().all(|v| v.is_finite()));
                }
            }
        }

        #[test]
        fn f32_round_trip(x in prop::array::uniform6(-5.0_f32..5.0)) {
            prop_assume!(x[..3].iter().map(|v| v * v).sum::<f32>() > 1e-4);
            prop_assume!(x[3..].iter().map(|v| v * v).sum::<f32>() > 1e-4);
            let back = spherical_to_twist(&twist_to_spherical(&x));
            for (a, b) in x.iter().zip(back.iter()) {
                prop_assert!((a - b).abs() <= 1e-5);
            }
        }
    }
}
