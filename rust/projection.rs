//! Projection onto the acceleration bounds of paper eq. 10.
//!
//! The robot's low-level controller limits how much the commanded twist may change from one
//! control step to the next: `lb < Ẋᵢ₊₁ − Ẋᵢ < ub` per component (m/s and rad/s per step), the
//! first step measured from the observed twist. [`project_acceleration`] walks the trajectory
//! forward and clamps each step's change into `[lb, ub]`. A step that already satisfies its
//! bound is left bit for bit as it was, and a clamped one becomes `previous + bound`, so the
//! projection is idempotent exactly, not just up to rounding. The change of a clamped step,
//! recomputed as `next − previous`, equals the bound up to one rounding of the twist (in
//! float32, ~1e-8 for twists near 0.1): the bounds hold to the working precision.

use crate::error::{Result, SlipMpcError, ensure_finite, ensure_rows, format_shape};
use crate::{Real, TWIST_DIM};

/// Per-component bounds `lb < 0 < ub` on the twist change per control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelerationBounds<T: Real> {
    lower: [T; 6],
    upper: [T; 6],
}

impl<T: Real> AccelerationBounds<T> {
    /// Bounds with `lower[j] < 0 < upper[j]` for every component (infinite bounds allowed:
    /// they leave that component free).
    pub fn new(lower: [T; 6], upper: [T; 6]) -> Result<Self> {
        for j in 0..TWIST_DIM {
            if lower[j].is_nan() || lower[j] >= T::ZERO {
                return Err(SlipMpcError::parameter(
                    "lb",
                    format!("every component must be < 0 (component {j})"),
                    lower[j],
                ));
            }
            if upper[j].is_nan() || upper[j] <= T::ZERO {
                return Err(SlipMpcError::parameter(
                    "ub",
                    format!("every component must be > 0 (component {j})"),
                    upper[j],
                ));
            }
        }
        Ok(Self { lower, upper })
    }

    /// Symmetric bounds `[−limit, limit]`, `limit > 0` per component.
    pub fn symmetric(limit: [T; 6]) -> Result<Self> {
        Self::new(limit.map(|v| -v), limit)
    }

    /// Lower bounds `lb`.
    pub fn lower(&self) -> &[T; 6] {
        &self.lower
    }

    /// Upper bounds `ub`.
    pub fn upper(&self) -> &[T; 6] {
        &self.upper
    }

    /// Projects one trajectory `[c][6]` in place (the caller has checked shapes).
    #[inline]
    pub fn project_in_place(&self, trajectory: &mut [T], observed: &[T; 6]) {
        let mut previous = *observed;
        for row in trajectory.chunks_exact_mut(TWIST_DIM) {
            for j in 0..TWIST_DIM {
                let change = row[j] - previous[j];
                if change < self.lower[j] {
                    row[j] = previous[j] + self.lower[j];
                } else if change > self.upper[j] {
                    row[j] = previous[j] + self.upper[j];
                }
                previous[j] = row[j];
            }
        }
    }

    /// Projects one trajectory `[c][6]` in place onto the bounds and, in the same walk, caps the
    /// norm of each step's linear and angular change at `caps` (`[m/s, rad/s]` per step,
    /// `≥ 0`): a change beyond a cap is scaled down along its own direction. A step within
    /// both is left bit for bit as it was.
    #[inline]
    pub fn project_capped_in_place(&self, trajectory: &mut [T], observed: &[T; 6], caps: [T; 2]) {
        let mut previous = *observed;
        for row in trajectory.chunks_exact_mut(TWIST_DIM) {
            let mut change = [T::ZERO; 6];
            let mut moved = [false; 6];
            for j in 0..TWIST_DIM {
                let c = row[j] - previous[j];
                change[j] = c.clamp_to(self.lower[j], self.upper[j]);
                moved[j] = change[j] != c;
            }
            for (part, &cap) in caps.iter().enumerate() {
                let block = 3 * part..3 * part + 3;
                let norm = change[block.clone()]
                    .iter()
                    .map(|&v| v * v)
                    .fold(T::ZERO, |a, b| a + b)
                    .sqrt();
                if norm > cap {
                    let scale = cap / norm;
                    for j in block {
                        change[j] *= scale;
                        moved[j] = true;
                    }
                }
            }
            // Only what was clamped or scaled is rewritten (as the plain projection does).
            for j in 0..TWIST_DIM {
                if moved[j] {
                    row[j] = previous[j] + change[j];
                }
            }
            previous.copy_from_slice(row);
        }
    }

    /// Projects `N` trajectories `[N][horizon][6]` in place, all from the same observed twist.
    pub fn project_batch_in_place(
        &self,
        trajectories: &mut [T],
        horizon: usize,
        observed: &[T; 6],
    ) -> Result<usize> {
        // Checked: a huge horizon would wrap to a zero chunk length and panic below.
        let tl = horizon.checked_mul(TWIST_DIM).unwrap_or(0);
        if tl == 0 || !trajectories.len().is_multiple_of(tl) {
            return Err(SlipMpcError::shape(
                "trajectories",
                format!("[N, {horizon}, 6]"),
                format!("{} values", trajectories.len()),
            ));
        }
        for trajectory in trajectories.chunks_exact_mut(tl) {
            self.project_in_place(trajectory, observed);
        }
        Ok(trajectories.len() / tl)
    }

    /// Whether every step's change (the first from `observed`) lies in `[lb, ub]` within `tol`.
    pub fn holds(&self, trajectory: &[T], observed: &[T; 6], tol: T) -> bool {
        let mut previous = *observed;
        for row in trajectory.chunks_exact(TWIST_DIM) {
            for j in 0..TWIST_DIM {
                let change = row[j] - previous[j];
                if change < self.lower[j] - tol || change > self.upper[j] + tol {
                    return false;
                }
                previous[j] = row[j];
            }
        }
        true
    }
}

/// Projects `trajectory` (`[c][6]`, flat, finite) onto `bounds` relative to `observed`, in
/// place. Checks shapes and finiteness.
pub fn project_acceleration<T: Real>(
    trajectory: &mut [T],
    observed: &[T],
    bounds: &AccelerationBounds<T>,
) -> Result<()> {
    ensure_rows("trajectory", trajectory.len(), TWIST_DIM)?;
    let observed: &[T; 6] = observed.try_into().map_err(|_| {
        SlipMpcError::shape(
            "observed",
            format_shape(&[TWIST_DIM]),
            format!("{} values", observed.len()),
        )
    })?;
    ensure_finite("trajectory", trajectory)?;
    ensure_finite("observed", observed)?;
    bounds.project_in_place(trajectory, observed);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn bounds_strategy() -> impl Strategy<Value = AccelerationBounds<f64>> {
        (
            prop::array::uniform6(0.001_f64..0.5),
            prop::array::uniform6(0.001_f64..0.5),
        )
            .prop_filter_map("valid bounds", |(l, u)| {
                AccelerationBounds::new(l.map(|v| -v), u).ok()
            })
    }

    proptest! {
        #[test]
        fn capped_changes_hold_and_a_plan_within_them_is_untouched(
            traj in prop::collection::vec(-3.0_f64..3.0, 60),
            observed in prop::array::uniform6(-3.0_f64..3.0),
            bounds in bounds_strategy(),
            caps in prop::array::uniform2(0.0_f64..2.0),
        ) {
            let mut once = traj.clone();
            bounds.project_capped_in_place(&mut once, &observed, caps);
            prop_assert!(bounds.holds(&once, &observed, 1e-9));
            let mut previous = observed;
            for row in once.chunks_exact(6) {
                for part in 0..2 {
                    let norm = (0..3)
                        .map(|j| (row[3 * part + j] - previous[3 * part + j]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    prop_assert!(norm <= caps[part] + 1e-9, "{norm} > {}", caps[part]);
                }
                previous.copy_from_slice(row);
            }
            let mut twice = once.clone();
            bounds.project_capped_in_place(&mut twice, &observed, caps);
            for (a, b) in once.iter().zip(&twice) {
                prop_assert!((a - b).abs() <= 1e-9, "{a} {b}");
            }
            // Infinite caps are the plain projection, bit for bit.
            let (mut plain, mut open) = (traj.clone(), traj);
            bounds.project_in_place(&mut plain, &observed);
            bounds.project_capped_in_place(&mut open, &observed, [f64::INFINITY; 2]);
            prop_assert_eq!(plain, open);
        }

        #[test]
        fn bounds_always_hold_and_projection_is_idempotent(
            traj in prop::collection::vec(-3.0_f64..3.0, 60),
            observed in prop::array::uniform6(-3.0_f64..3.0),
            bounds in bounds_strategy(),
        ) {
            let mut once = traj.clone();
            project_acceleration(&mut once, &observed, &bounds).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(bounds.holds(&once, &observed, 1e-12));
            let mut twice = once.clone();
            bounds.project_in_place(&mut twice, &observed);
            prop_assert_eq!(&once, &twice);
        }

        #[test]
        fn feasible_trajectories_are_untouched(
            steps in prop::collection::vec(prop::array::uniform6(-0.1_f64..0.1), 10),
            observed in prop::array::uniform6(-1.0_f64..1.0),
        ) {
            let bounds = AccelerationBounds::symmetric([0.1; 6]).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let mut traj = Vec::new();
            let mut x = observed;
            for d in &steps {
                for j in 0..6 { x[j] += d[j] * 0.999; }
                traj.extend_from_slice(&x);
            }
            let mut projected = traj.clone();
            bounds.project_in_place(&mut projected, &observed);
            prop_assert_eq!(projected, traj);
        }
    }

    #[test]
    fn clamps_a_step_change() {
        let bounds = AccelerationBounds::new([-0.1; 6], [0.2; 6]);
        let Ok(bounds) = bounds else {
            unreachable!("valid bounds")
        };
        let mut traj = vec![0.0_f64; 12];
        traj[0] = 1.0; // +1.0 from rest: limited to +0.2, then +0.2 again
        traj[6] = 1.0;
        traj[7] = -1.0; // -1.0 on the second step only: limited to -0.1
        let r = project_acceleration(&mut traj, &[0.0; 6], &bounds);
        assert!(r.is_ok());
        assert!((traj[0] - 0.2).abs() < 1e-15 && (traj[6] - 0.4).abs() < 1e-15);
        assert!((traj[7] + 0.1).abs() < 1e-15 && traj[1] == 0.0);
    }

    #[test]
    fn rejects_bad_bounds_and_inputs() {
        assert!(AccelerationBounds::new([0.0; 6], [1.0; 6]).is_err());
        assert!(AccelerationBounds::new([-1.0; 6], [0.0; 6]).is_err());
        assert!(AccelerationBounds::new([f64::NAN; 6], [1.0; 6]).is_err());
        assert!(AccelerationBounds::<f64>::new([f64::NEG_INFINITY; 6], [f64::INFINITY; 6]).is_ok());
        let Ok(b) = AccelerationBounds::symmetric([0.1; 6]) else {
            unreachable!("valid bounds")
        };
        assert!(project_acceleration(&mut [0.0; 7], &[0.0; 6], &b).is_err());
        assert!(project_acceleration(&mut [0.0; 6], &[0.0; 5], &b).is_err());
        assert!(matches!(
            project_acceleration(&mut [0.0; 6], &[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0], &b),
            Err(SlipMpcError::NonFinite { index: 1, .. })
        ));
        assert!(
            b.project_batch_in_place(&mut [0.0; 61], 10, &[0.0; 6])
                .is_err()
        );
    }
}
