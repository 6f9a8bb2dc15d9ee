//! Trajectory modulation: reference twists + basis weights → executed twists.
//!
//! For weights `w` (`n × 6`), the residual over the horizon is `ζᵈ = wᵀΦ` (`6 × c`, stored here
//! as `[c][6]`). It is added to the reference's spherical coordinates and mapped back:
//! `Ẋᵢ = S⁻¹(S(Ẋᵢʳᵉᶠ) + ζᵢᵈ)`, with `S` the map of [`crate::spherical`].
//!
//! The executed twist is formed as `Ẋʳᵉᶠ + (S⁻¹(S(Ẋʳᵉᶠ) + ζ) − S⁻¹(S(Ẋʳᵉᶠ)))`: the same
//! quantity up to rounding, but exactly the reference's values when `w = 0` (a −0.0 comes back
//! as +0.0, since −0.0 + 0.0 = +0.0), so an unmodified plan is executed as it was.
//!
//! All buffers are row-major: a reference is `[c][6]`, a weight matrix `[n][6]`, a batch of
//! `N` candidates `[N][n][6]` → `[N][c][6]`.

use crate::basis::GaussianBasis;
use crate::error::{Result, SlipMpcError, ensure_finite, format_shape};
use crate::spherical::{spherical_to_twist, twist_to_spherical};
use crate::{Real, TWIST_DIM};

/// Most values a batch of plans (or of their weights) may hold: 2²⁸, 1 GiB of f32 (2 of f64).
/// Beyond it a size error, not an allocation that aborts the process.
pub const MAX_BATCH_VALUES: usize = 1 << 28;

/// `count` `items` of `each` values, or an error naming `what` when they exceed
/// [`MAX_BATCH_VALUES`].
pub(crate) fn batch_values(what: &str, items: &str, count: usize, each: usize) -> Result<usize> {
    match count.checked_mul(each) {
        Some(total) if total <= MAX_BATCH_VALUES => Ok(total),
        _ => Err(SlipMpcError::parameter(
            what,
            format!(
                "at most {} {items} of {each} values (2^28 values in all)",
                MAX_BATCH_VALUES / each.max(1)
            ),
            format!("{count} {items}"),
        )),
    }
}

/// (candidate, step) pairs modulated together in [`Modulator::modulate_batch_into`].
const BLOCK: usize = 64;

/// A reference trajectory prepared for fast repeated modulation: its spherical form and the
/// basis are computed once, then any number of candidate weights are applied with no
/// allocation.
#[derive(Debug, Clone)]
pub struct Modulator<T: Real> {
    n_basis: usize,
    horizon: usize,
    /// Φᵀ as `[c][n]`.
    basis_t: Vec<T>,
    /// Gram matrix ΦΦᵀ as `[n][n]`, for ‖ζ‖² without forming ζ.
    gram: Vec<T>,
    reference: Vec<T>,
    reference_spherical: Vec<T>,
    /// `S⁻¹(S(reference))`, the reference as the round trip reproduces it.
    reference_round_trip: Vec<T>,
}

impl<T: Real> Modulator<T> {
    /// Prepares `reference` (`[horizon][6]`, finite) for modulation with `basis`.
    pub fn new(basis: &GaussianBasis, reference: &[T]) -> Result<Self> {
        let n = basis.n_basis();
        let c = basis.horizon();
        let phi = basis.matrix();
        let mut gram = Vec::with_capacity(n * n);
        for a in 0..n {
            for b in 0..n {
                gram.push(T::from_f64(phi.row(a).dot(&phi.row(b))));
            }
        }
        let mut modulator = Self {
            n_basis: n,
            horizon: c,
            basis_t: basis.transposed_flat(),
            gram,
            reference: vec![T::ZERO; c * TWIST_DIM],
            reference_spherical: vec![T::ZERO; c * TWIST_DIM],
            reference_round_trip: vec![T::ZERO; c * TWIST_DIM],
        };
        modulator.set_reference(reference)?;
        Ok(modulator)
    }

    /// Replaces the reference (`[horizon][6]`, finite) without allocating.
    pub fn set_reference(&mut self, reference: &[T]) -> Result<()> {
        let expected = self.horizon * TWIST_DIM;
        if reference.len() != expected {
            return Err(SlipMpcError::shape(
                "reference",
                format_shape(&[self.horizon, TWIST_DIM]),
                format!("{} values", reference.len()),
            ));
        }
        ensure_finite("reference", reference)?;
        self.reference.copy_from_slice(reference);
        for (row, ((x, s), back)) in reference
            .chunks_exact(TWIST_DIM)
            .zip(self.reference_spherical.chunks_exact_mut(TWIST_DIM))
            .zip(self.reference_round_trip.chunks_exact_mut(TWIST_DIM))
            .enumerate()
        {
            let mut twist = [T::ZERO; 6];
            twist.copy_from_slice(x);
            let sph = twist_to_spherical(&twist);
            let round_trip = spherical_to_twist(&sph);
            // A finite twist whose norm overflows would make every candidate NaN.
            if !sph.iter().chain(&round_trip).all(|v| v.is_finite()) {
                return Err(crate::spherical::overflow("reference", row, &twist));
            }
            s.copy_from_slice(&sph);
            back.copy_from_slice(&round_trip);
        }
        Ok(())
    }

    /// Number of basis functions `n`.
    pub fn n_basis(&self) -> usize {
        self.n_basis
    }

    /// Horizon `c`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The reference, `[c][6]`.
    pub fn reference(&self) -> &[T] {
        &self.reference
    }

    /// The reference in spherical coordinates, `[c][6]`.
    pub fn reference_spherical(&self) -> &[T] {
        &self.reference_spherical
    }

    /// Values in one weight matrix, `n × 6`.
    pub fn weights_len(&self) -> usize {
        self.n_basis * TWIST_DIM
    }

    /// Values in one trajectory, `c × 6`.
    pub fn trajectory_len(&self) -> usize {
        self.horizon * TWIST_DIM
    }

    /// The residual `ζᵈ = wᵀΦ` as `[c][6]` for one weight matrix `[n][6]`.
    pub fn residuals_into(&self, weights: &[T], out: &mut [T]) -> Result<()> {
        self.check_single(weights, out)?;
        for (t, row) in out.chunks_exact_mut(TWIST_DIM).enumerate() {
            row.copy_from_slice(&self.residual_at(weights, t));
        }
        Ok(())
    }

    /// `‖ζᵈ‖²`, each of the `6c` residual coordinates squared and summed, for one weight
    /// matrix `[n][6]`: `Σ_j w_jᵀ (ΦΦᵀ) w_j`, without forming ζ.
    pub fn residual_norm_sq(&self, weights: &[T]) -> Result<T> {
        self.check_weights(weights.len(), 1)?;
        Ok(self.residual_norm_sq_unchecked(weights))
    }

    /// [`Self::residual_norm_sq`] for a weight matrix whose length the caller has checked
    /// (crate-internal: a short slice would index out of bounds).
    #[inline]
    pub(crate) fn residual_norm_sq_unchecked(&self, weights: &[T]) -> T {
        let n = self.n_basis;
        let mut total = T::ZERO;
        for a in 0..n {
            for b in 0..n {
                let g = self.gram[a * n + b];
                let mut dot = T::ZERO;
                for j in 0..TWIST_DIM {
                    dot += weights[a * TWIST_DIM + j] * weights[b * TWIST_DIM + j];
                }
                total += g * dot;
            }
        }
        total
    }

    /// Executed trajectory `[c][6]` for one weight matrix `[n][6]`.
    pub fn modulate_into(&self, weights: &[T], out: &mut [T]) -> Result<()> {
        self.check_single(weights, out)?;
        self.modulate_one(weights, out);
        Ok(())
    }

    /// Executed trajectories `[N][c][6]` for `N` weight matrices `[N][n][6]`; returns `N`.
    /// No allocation: `out` is written in place.
    pub fn modulate_batch_into(&self, weights: &[T], out: &mut [T]) -> Result<usize> {
        let wl = self.weights_len();
        let count = weights.len() / wl;
        self.check_weights(weights.len(), count)?;
        let tl = self.trajectory_len();
        if out.len() != count * tl {
            return Err(SlipMpcError::shape(
                "output buffer",
                format_shape(&[count, self.horizon, TWIST_DIM]),
                format!("{} values", out.len()),
            ));
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the running CPU has AVX2, the only feature `modulate_blocks_avx2` is
            // compiled for. Same arithmetic, so the results are bit-identical to the
            // baseline path (no FMA contraction happens in Rust).
            #[allow(unsafe_code)]
            unsafe {
                self.modulate_blocks_avx2(weights, count, out);
            }
            return Ok(count);
        }
        self.modulate_blocks(weights, count, out);
        Ok(count)
    }

    #[inline(always)]
    fn residual_at(&self, weights: &[T], t: usize) -> [T; 6] {
        let n = self.n_basis;
        let phi = &self.basis_t[t * n..(t + 1) * n];
        let mut z = [T::ZERO; 6];
        for (k, &p) in phi.iter().enumerate() {
            let w = &weights[k * TWIST_DIM..(k + 1) * TWIST_DIM];
            for j in 0..TWIST_DIM {
                z[j] += w[j] * p;
            }
        }
        z
    }

    #[inline(always)]
    fn modulate_blocks(&self, weights: &[T], count: usize, out: &mut [T]) {
        let steps = count * self.horizon;
        let mut first = 0;
        while first < steps {
            let len = BLOCK.min(steps - first);
            self.modulate_block(weights, first, len, out);
            first += len;
        }
    }

    /// [`Self::modulate_blocks`] compiled for AVX2 (8 f32 or 4 f64 lanes instead of SSE2's
    /// 4 or 2): the wheel targets baseline x86-64, so the wide path is chosen at run time.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn modulate_blocks_avx2(&self, weights: &[T], count: usize, out: &mut [T]) {
        self.modulate_blocks(weights, count, out);
    }

    /// Modulates the `len ≤ BLOCK` (candidate, step) pairs from flat pair index `first`
    /// (pair `p` is candidate `p / c`, step `p % c`). Structure of arrays, so that the four
    /// angle arrays go through one vectorised `sin_cos` each.
    #[inline(always)]
    fn modulate_block(&self, weights: &[T], first: usize, len: usize, out: &mut [T]) {
        let c = self.horizon;
        let wl = self.weights_len();
        let mut sph = [[T::ZERO; BLOCK]; TWIST_DIM];
        let (mut candidate, mut t) = (first / c, first % c);
        for i in 0..len {
            let z = self.residual_at(&weights[candidate * wl..(candidate + 1) * wl], t);
            let s_ref = &self.reference_spherical[t * TWIST_DIM..(t + 1) * TWIST_DIM];
            for j in 0..TWIST_DIM {
                sph[j][i] = s_ref[j] + z[j];
            }
            t += 1;
            if t == c {
                t = 0;
                candidate += 1;
            }
        }
        let mut sin = [[T::ZERO; BLOCK]; 4];
        let mut cos = [[T::ZERO; BLOCK]; 4];
        for (a, angle) in [1, 2, 4, 5].into_iter().enumerate() {
            T::sin_cos_slice(&sph[angle][..len], &mut sin[a][..len], &mut cos[a][..len]);
        }
        let block_out = &mut out[first * TWIST_DIM..(first + len) * TWIST_DIM];
        let mut t = first % c;
        for (i, o) in block_out.chunks_exact_mut(TWIST_DIM).enumerate() {
            let x_ref = &self.reference[t * TWIST_DIM..(t + 1) * TWIST_DIM];
            let back = &self.reference_round_trip[t * TWIST_DIM..(t + 1) * TWIST_DIM];
            let rv_xy = sph[0][i] * sin[1][i];
            let rw_xy = sph[3][i] * sin[3][i];
            let x = [
                rv_xy * cos[0][i],
                rv_xy * sin[0][i],
                sph[0][i] * cos[1][i],
                rw_xy * cos[2][i],
                rw_xy * sin[2][i],
                sph[3][i] * cos[3][i],
            ];
            for j in 0..TWIST_DIM {
                o[j] = x_ref[j] + (x[j] - back[j]);
            }
            t += 1;
            if t == c {
                t = 0;
            }
        }
    }

    #[inline(always)]
    fn modulate_one(&self, weights: &[T], out: &mut [T]) {
        for (t, ((o, x_ref), (s_ref, back))) in out
            .chunks_exact_mut(TWIST_DIM)
            .zip(self.reference.chunks_exact(TWIST_DIM))
            .zip(
                self.reference_spherical
                    .chunks_exact(TWIST_DIM)
                    .zip(self.reference_round_trip.chunks_exact(TWIST_DIM)),
            )
            .enumerate()
        {
            let z = self.residual_at(weights, t);
            let mut s = [T::ZERO; 6];
            for j in 0..TWIST_DIM {
                s[j] = s_ref[j] + z[j];
            }
            let x = spherical_to_twist(&s);
            for j in 0..TWIST_DIM {
                o[j] = x_ref[j] + (x[j] - back[j]);
            }
        }
    }

    fn check_weights(&self, len: usize, count: usize) -> Result<()> {
        let wl = self.weights_len();
        if !len.is_multiple_of(wl) || len / wl != count {
            let expected = if count == 1 {
                format_shape(&[self.n_basis, TWIST_DIM])
            } else {
                format!("[N, {}, {}]", self.n_basis, TWIST_DIM)
            };
            return Err(SlipMpcError::shape(
                "weights",
                expected,
                format!("{len} values"),
            ));
        }
        Ok(())
    }

    fn check_single(&self, weights: &[T], out: &[T]) -> Result<()> {
        self.check_weights(weights.len(), 1)?;
        if out.len() != self.trajectory_len() {
            return Err(SlipMpcError::shape(
                "output buffer",
                format_shape(&[self.horizon, TWIST_DIM]),
                format!("{} values", out.len()),
            ));
        }
        Ok(())
    }
}

/// Modulates `reference` (`[c][6]`) with `weights` (`[n][6]` or `[N][n][6]`, flat), returning
/// the executed trajectories (`[c][6]` or `[N][c][6]`, flat; empty for `N = 0`). Checks shapes
/// and finiteness.
pub fn modulate<T: Real>(reference: &[T], weights: &[T], basis: &GaussianBasis) -> Result<Vec<T>> {
    ensure_finite("weights", weights)?;
    let modulator = Modulator::new(basis, reference)?;
    let wl = modulator.weights_len();
    if !weights.len().is_multiple_of(wl) {
        return Err(SlipMpcError::shape(
            "weights",
            format!(
                "[{n}, 6] or [N, {n}, 6] (a multiple of {wl} values)",
                n = basis.n_basis()
            ),
            format!("{} values", weights.len()),
        ));
    }
    let plans = batch_values(
        "weights",
        "plans",
        weights.len() / wl,
        modulator.trajectory_len(),
    )?;
    let mut out = vec![T::ZERO; plans];
    modulator.modulate_batch_into(weights, &mut out)?;
    // Finite weights can still push ρ + ζ or the angles' images past the type's range; the
    // optimiser's are bounded by its spreads, a caller's need not be.
    if let Some(index) = out.iter().position(|v| !v.is_finite()) {
        let tl = modulator.trajectory_len();
        let candidate = index / tl;
        return Err(SlipMpcError::parameter(
            "weights",
            format!(
                "must give a finite plan in {}: the residuals are added to ρ, θ, φ (m/s, rad/s, \
                 rad) and must stay within the type's range",
                std::any::type_name::<T>()
            ),
            format!(
                "candidate {candidate}, whose plan overflows at row {} (largest |weight| {})",
                index % tl / TWIST_DIM,
                crate::error::show_number(
                    weights[candidate * wl..(candidate + 1) * wl]
                        .iter()
                        .map(|&v| if v < T::ZERO { -v } else { v })
                        .fold(T::ZERO, |m, v| if v > m { v } else { m })
                )
            ),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spherical::spherical_to_twist;
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    fn unwrap<V>(r: Result<V>) -> std::result::Result<V, TestCaseError> {
        r.map_err(|e| TestCaseError::fail(e.to_string()))
    }

    #[test]
    fn a_batch_too_large_to_allocate_is_a_size_error() {
        // 10 923 plans of 4096 steps (2²⁸ values hold 10 922) from 65 k weights.
        let basis = GaussianBasis::new(1, 4096, 0.015).unwrap_or_default();
        let reference = vec![0.0_f32; 4096 * 6];
        let weights = vec![0.0_f32; 10_923 * 6];
        let e = modulate(&reference, &weights, &basis)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("at most 10922 plans of 24576 values (2^28 values in all), got 10923 plans"),
            "{e}"
        );
        assert!(modulate(&reference, &weights[..100 * 6], &basis).is_ok());
    }

    fn traj(c: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(-1.0_f64..1.0, c * 6)
    }

    proptest! {
        #[test]
        fn zero_weights_return_the_reference_exactly(reference in traj(10), n_candidates in 1_usize..5) {
            let basis = GaussianBasis::default();
            let out = unwrap(modulate(&reference, &vec![0.0; n_candidates * 18], &basis))?;
            for candidate in out.chunks_exact(60) {
                prop_assert_eq!(candidate, &reference[..]);
            }
        }

        #[test]
        fn matches_the_direct_formula(reference in traj(10), w in prop::collection::vec(-0.5_f64..0.5, 18)) {
            let basis = GaussianBasis::default();
            let out = unwrap(modulate(&reference, &w, &basis))?;
            // Independent path: ζ = wᵀΦ with nalgebra, then S⁻¹(S(x) + ζ).
            let wm = DMatrix::from_row_slice(3, 6, &w);
            let zeta = wm.transpose() * basis.matrix(); // 6 × c
            for t in 0..10 {
                let x: [f64; 6] = reference[t * 6..t * 6 + 6].try_into().unwrap_or([0.0; 6]);
                let mut s = crate::spherical::twist_to_spherical(&x);
                for j in 0..6 { s[j] += zeta[(j, t)]; }
                let direct = spherical_to_twist(&s);
                for j in 0..6 {
                    prop_assert!((direct[j] - out[t * 6 + j]).abs() < 1e-12);
                }
            }
            // ‖ζ‖² by the Gram form equals the direct sum of squares.
            let m = unwrap(Modulator::new(&basis, &reference))?;
            let direct: f64 = zeta.iter().map(|v| v * v).sum();
            prop_assert!((unwrap(m.residual_norm_sq(&w))? - direct).abs() < 1e-12);
            let mut z = vec![0.0; 60];
            unwrap(m.residuals_into(&w, &mut z))?;
            for t in 0..10 { for j in 0..6 { prop_assert!((z[t * 6 + j] - zeta[(j, t)]).abs() < 1e-15); } }
        }

        #[test]
        fn batch_equals_one_at_a_time(reference in traj(10), w in prop::collection::vec(-1.0_f64..1.0, 4 * 18)) {
            let basis = GaussianBasis::default();
            let m = unwrap(Modulator::new(&basis, &reference))?;
            let mut batch = vec![0.0; 4 * 60];
            prop_assert_eq!(unwrap(m.modulate_batch_into(&w, &mut batch))?, 4);
            let mut one = vec![0.0; 60];
            for i in 0..4 {
                unwrap(m.modulate_into(&w[i * 18..(i + 1) * 18], &mut one))?;
                prop_assert_eq!(&batch[i * 60..(i + 1) * 60], &one[..]);
            }
        }
    }

    #[test]
    fn constant_weights_give_constant_residuals() -> std::result::Result<(), TestCaseError> {
        // Columns of Φ sum to 1, so equal weights on every basis function add the same residual
        // at every step: +0.5 on ρ_v speeds a 1 m/s x-motion up to 1.5 m/s; +π/2 on θ_v turns it
        // into a y-motion.
        let basis = GaussianBasis::default();
        let reference: Vec<f64> = (0..10)
            .flat_map(|_| [1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let mut w = [0.0; 18];
        for k in 0..3 {
            w[k * 6] = 0.5;
        }
        let out = unwrap(modulate(&reference, &w, &basis))?;
        for row in out.chunks_exact(6) {
            assert!((row[0] - 1.5).abs() < 1e-12 && row[1..].iter().all(|v| v.abs() < 1e-12));
        }
        let mut w = [0.0; 18];
        for k in 0..3 {
            w[k * 6 + 1] = std::f64::consts::FRAC_PI_2;
        }
        let out = unwrap(modulate(&reference, &w, &basis))?;
        for row in out.chunks_exact(6) {
            assert!(row[0].abs() < 1e-12 && (row[1] - 1.0).abs() < 1e-12);
        }
        Ok(())
    }

    #[test]
    fn rejects_bad_shapes_and_values() {
        let basis = GaussianBasis::default();
        let reference = vec![0.1_f64; 60];
        assert!(matches!(
            modulate(&reference[..54], &[0.0; 18], &basis),
            Err(SlipMpcError::Shape { .. })
        ));
        assert!(matches!(
            modulate(&reference, &[0.0; 17], &basis),
            Err(SlipMpcError::Shape { .. })
        ));
        assert!(modulate(&reference, &[], &basis).is_ok_and(|v| v.is_empty()));
        let mut w = [0.0; 18];
        w[4] = f64::NAN;
        assert!(matches!(
            modulate(&reference, &w, &basis),
            Err(SlipMpcError::NonFinite { index: 4, .. })
        ));
        let mut bad = reference.clone();
        bad[7] = f64::INFINITY;
        assert!(matches!(
            modulate(&bad, &[0.0; 18], &basis),
            Err(SlipMpcError::NonFinite { index: 7, .. })
        ));
        let m = Modulator::new(&basis, &reference);
        assert!(m.is_ok_and(|m| m.modulate_batch_into(&[0.0; 36], &mut [0.0; 60]).is_err()));
    }

    #[test]
    fn finite_inputs_that_overflow_are_errors() {
        let basis = GaussianBasis::default();
        // A reference whose speed overflows f32: every candidate was NaN.
        let mut reference = vec![0.0_f32; 60];
        reference[2 * 6] = 3e38;
        reference[2 * 6 + 1] = 3e38;
        let e = modulate(&reference, &[0.0; 18], &basis);
        assert!(
            matches!(&e, Err(SlipMpcError::InvalidParameter { name, got, .. }) if name == "reference" && got.starts_with("row 2 = ")),
            "{e:?}"
        );
        // Weights that push ρ + ζ past f32's range (ρ = 3e38 maps: only ρ + 1e38 overflows).
        let mut reference = vec![0.1_f32; 60];
        reference[0] = 3e38;
        let mut w = vec![0.0_f32; 36];
        for k in 0..3 {
            w[18 + k * 6] = 1e38;
        }
        let e = modulate(&reference, &w, &basis);
        assert!(
            matches!(&e, Err(SlipMpcError::InvalidParameter { name, got, .. }) if name == "weights" && got.starts_with("candidate 1,")),
            "{e:?}"
        );
        // Large weights that stay in range modulate.
        reference[0] = 0.1;
        w[18..].fill(1e30);
        assert!(modulate(&reference, &w, &basis).is_ok_and(|v| v.iter().all(|x| x.is_finite())));
    }

    proptest! {
        #[test]
        fn any_finite_f32_weights_give_a_finite_plan_or_an_error(
            reference in prop::collection::vec(-17.0_f32..17.0, 60),
            w in prop::collection::vec(prop::num::f32::NORMAL | prop::num::f32::SUBNORMAL | prop::num::f32::ZERO, 18),
        ) {
            let basis = GaussianBasis::default();
            if let Ok(out) = modulate(&reference, &w, &basis) {
                prop_assert!(out.iter().all(|v| v.is_finite()));
            }
        }
    }
}
