//! The receding-horizon trajectory controller: one call per control step.
//!
//! [`TrajectoryController`] is generic over what scores a plan: a forward model and classifier
//! ([`crate::inference::SplitSlipModel`], [`crate::inference::ContractSlipModel`]) make it the
//! proactive controller, the reactive acceleration rule
//! ([`crate::reactive::ReactiveAccelerationRule`]) the reactive trajectory controller.
//!
//! Each step: set the observed context on the slip evaluator; evaluate the reference (projected
//! onto the acceleration bounds) at batch 1; if no slip is predicted over the horizon, execute
//! it unmodified (the fast path, as in the paper); otherwise optimise the basis weights
//! ([`crate::optimiser`]) and execute the first twist of the best plan — but only if that plan
//! is predicted safer than the reference by `min_risk_reduction` (its largest predicted slip
//! over the horizon, under an ensemble's upper bound). Otherwise, and so also when no plan in
//! the bounds is predicted slip-free and none is clearly safer, the projected reference is
//! executed: a bend the models cannot tell apart from the reference is not worth its risk.
//! [`TrajectoryController::follow`] executes the projected reference without optimising (for
//! when there is nothing planned left to bend, e.g. at the goal).
//! With [`OptimiserConfig::gentle_bends`] every candidate is also capped at the reference's
//! largest acceleration over the horizon, so that no bend loads the grasp harder than the
//! reference would, a harm the learned models may not see. Unless
//! [`OptimiserConfig::hasten`] is set, every candidate's linear speed is also capped at the
//! reference's, step by step: bends change the plan's timing by slowing it only, so the hand
//! never runs ahead of the plan and past where it stops.

use std::time::{Duration, Instant};

use crate::basis::GaussianBasis;
use crate::contract::TWIST_DIM;
use crate::error::{Result, SlipMpcError, ensure_finite, ensure_twists, format_shape};
use crate::inference::ContextualSlipModel;
use crate::optimiser::{Optimiser, OptimiserConfig, SlipEvaluator};

/// What one control step decided.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// The twist to command now, `[6]` (m/s, rad/s): the plan's first step.
    pub command: [f32; 6],
    /// The executed plan over the horizon, `[c][6]`.
    pub plan: Vec<f32>,
    /// Its predicted slip probability per step, `[c]`.
    pub slip_prob: Vec<f32>,
    /// `‖ζ‖²` of the plan (ROV; 0 on the fast path).
    pub rov: f64,
    /// Optimiser iterations (0 on the fast path).
    pub iterations: usize,
    /// Candidates evaluated, the fast path's reference included.
    pub evaluations: usize,
    /// Whether the plan is predicted slip-free at every step.
    pub feasible: bool,
    /// Whether the optimiser ran (false: the reference was predicted slip-free).
    pub optimised: bool,
    /// Whether a bent plan replaced the reference (false on the fast path, when no plan was
    /// predicted safer than the reference by the margin, and when the best plan found is the
    /// projected reference itself).
    pub accepted: bool,
    /// Wall time of the step, ms.
    pub elapsed_ms: f64,
    /// Of which spent inside the forward model (ONNX Runtime), ms.
    pub inference_ms: f64,
}

/// Times the calls into a slip evaluator.
struct Timed<'a, E> {
    inner: &'a mut E,
    spent: Duration,
}

impl<E: SlipEvaluator> SlipEvaluator for Timed<'_, E> {
    fn evaluate(&mut self, plans: &[f32], count: usize, slip_prob: &mut [f32]) -> Result<()> {
        let start = Instant::now();
        let r = self.inner.evaluate(plans, count, slip_prob);
        self.spent += start.elapsed();
        r
    }
}

/// Receding-horizon trajectory modulation around a slip evaluator `M`.
#[derive(Debug)]
pub struct TrajectoryController<M: ContextualSlipModel> {
    model: M,
    optimiser: Optimiser,
    horizon: usize,
    slip: Vec<f32>,
}

impl<M: ContextualSlipModel> TrajectoryController<M> {
    /// A controller over `model` with `basis` and optimiser `config`.
    pub fn new(model: M, basis: &GaussianBasis, config: OptimiserConfig) -> Result<Self> {
        let mut model = model;
        model.set_uncertainty(config.uncertainty)?;
        if basis.horizon() != model.horizon() {
            return Err(SlipMpcError::parameter(
                "horizon",
                format!(
                    "must equal the forward model's horizon ({})",
                    model.horizon()
                ),
                basis.horizon(),
            ));
        }
        Ok(Self {
            optimiser: Optimiser::new(basis, config)?,
            horizon: basis.horizon(),
            slip: vec![0.0; basis.horizon()],
            model,
        })
    }

    /// The optimiser settings.
    pub fn config(&self) -> &OptimiserConfig {
        self.optimiser.config()
    }

    /// The forward model.
    pub fn model_mut(&mut self) -> &mut M {
        &mut self.model
    }

    /// Clears the warm start and re-seeds the sampler (call between trials).
    pub fn reset(&mut self) {
        self.optimiser.reset();
    }

    /// One control step.
    ///
    /// * `tactile_context`: `[10][48]` last observed tactile frames (sensor units), oldest
    ///   first;
    /// * `robot_context`: `[10][6]` measured hand twists at those frames (m/s, rad/s);
    /// * `reference`: `[c][6]` reference twists from now over the horizon;
    /// * `observed`: `[6]` the hand's current measured twist (the acceleration bounds are
    ///   measured from it).
    pub fn step(
        &mut self,
        tactile_context: &[f32],
        robot_context: &[f32],
        reference: &[f32],
        observed: &[f32],
    ) -> Result<StepResult> {
        let start = Instant::now();
        let (plan, observed, fast_inference) =
            self.evaluate_reference(tactile_context, robot_context, reference, observed, true)?;
        let threshold = self.optimiser.config().threshold;
        if self.slip.iter().all(|&p| f64::from(p) < threshold) {
            return checked(self.reference_result(plan, start, fast_inference));
        }
        let mut timed = Timed {
            inner: &mut self.model,
            spent: fast_inference,
        };
        let solution = self.optimiser.optimise(&mut timed, reference, &observed)?;
        let spent = timed.spent;
        let margin = self.optimiser.config().min_risk_reduction;
        let accepted = risk(&solution.slip_prob) + margin <= risk(&self.slip);
        if !accepted {
            // Do no harm: keep the (projected) reference, reported as it was predicted (to
            // slip: it did not take the fast path); the next search does not start from a bend
            // that was not executed.
            return checked(StepResult {
                iterations: solution.iterations,
                evaluations: solution.evaluations + 1,
                optimised: true,
                ..self.reference_result(plan, start, spent)
            });
        }
        // With no margin the search's best can be the projected reference itself: executed,
        // but nothing was bent.
        let bent = solution.plan != plan;
        checked(StepResult {
            command: first_twist(&solution.plan),
            plan: solution.plan,
            slip_prob: solution.slip_prob,
            rov: solution.objective,
            iterations: solution.iterations,
            evaluations: solution.evaluations + 1,
            feasible: solution.feasible,
            optimised: true,
            accepted: bent,
            elapsed_ms: elapsed_ms(start),
            inference_ms: spent.as_secs_f64() * 1e3,
        })
    }

    /// One control step that executes the reference, projected onto the acceleration bounds
    /// (not onto the gentle caps: there is no bend to be gentle about), whatever slip is
    /// predicted for it: for when there is no planned motion left to bend (the plan has come
    /// to rest and the reference only brings the hand to the goal and holds it there). The
    /// inputs are those of [`Self::step`] and checked alike; the result reports the
    /// reference's predicted slip (`feasible` says whether it is predicted slip-free).
    pub fn follow(
        &mut self,
        tactile_context: &[f32],
        robot_context: &[f32],
        reference: &[f32],
        observed: &[f32],
    ) -> Result<StepResult> {
        let start = Instant::now();
        let (plan, _, fast_inference) =
            self.evaluate_reference(tactile_context, robot_context, reference, observed, false)?;
        checked(self.reference_result(plan, start, fast_inference))
    }

    /// Checks the inputs, sets the context and predicts slip for the projected reference
    /// (into `self.slip`; with `capped`, onto the gentle caps too where they are on):
    /// the plan, the observed twist and the time spent in inference.
    fn evaluate_reference(
        &mut self,
        tactile_context: &[f32],
        robot_context: &[f32],
        reference: &[f32],
        observed: &[f32],
        capped: bool,
    ) -> Result<(Vec<f32>, [f32; 6], Duration)> {
        let c = self.horizon;
        if reference.len() != c * TWIST_DIM {
            return Err(SlipMpcError::shape(
                "reference",
                format_shape(&[c, TWIST_DIM]),
                format!("{} values", reference.len()),
            ));
        }
        // Physical magnitudes before any trigonometry: a finite 2e38 passes a finiteness check
        // but overflows the spherical radius, and the plan came back NaN.
        ensure_twists("reference", reference)?;
        let observed: [f32; 6] = observed.try_into().map_err(|_| {
            SlipMpcError::shape(
                "observed",
                format_shape(&[TWIST_DIM]),
                format!("{} values", observed.len()),
            )
        })?;
        ensure_twists("observed", &observed)?;
        let inference = Instant::now();
        self.model.set_context(tactile_context, robot_context)?;
        let plan = if capped {
            self.optimiser.projected_reference(reference, &observed)?
        } else {
            self.optimiser.bounded_reference(reference, &observed)?
        };
        self.model.evaluate_one(&plan, &mut self.slip)?;
        crate::optimiser::ensure_probabilities(&self.slip)?;
        Ok((plan, observed, inference.elapsed()))
    }

    /// The step that executes the projected reference `plan` (no optimisation; unchecked).
    fn reference_result(
        &mut self,
        plan: Vec<f32>,
        start: Instant,
        inference: Duration,
    ) -> StepResult {
        // The next optimisation, if any, starts from the reference again.
        self.optimiser.clear_warm_start();
        let threshold = self.optimiser.config().threshold;
        StepResult {
            command: first_twist(&plan),
            slip_prob: self.slip.clone(),
            plan,
            rov: 0.0,
            iterations: 0,
            evaluations: 1,
            feasible: self.slip.iter().all(|&p| f64::from(p) < threshold),
            optimised: false,
            accepted: false,
            elapsed_ms: elapsed_ms(start),
            inference_ms: inference.as_secs_f64() * 1e3,
        }
    }
}

/// A plan's risk: its largest predicted slip over the horizon.
fn risk(slip: &[f32]) -> f64 {
    slip.iter().fold(0.0_f64, |m, &p| m.max(f64::from(p)))
}

/// The result, or an error if any number in it is not finite: with the inputs bounded nothing
/// should overflow, and a NaN command must never reach an arm whatever went wrong upstream.
fn checked(result: StepResult) -> Result<StepResult> {
    ensure_finite("step output command", &result.command)?;
    ensure_finite("step output plan", &result.plan)?;
    ensure_finite("step output slip_prob", &result.slip_prob)?;
    ensure_finite("step output rov", &[result.rov])?;
    Ok(result)
}

fn first_twist(plan: &[f32]) -> [f32; 6] {
    let mut out = [0.0; 6];
    out.copy_from_slice(&plan[..TWIST_DIM]);
    out
}

fn elapsed_ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inference::check_context;

    /// Slip when the plan's speed exceeds a limit that the context sets (its first value),
    /// so that the controller's use of the context is visible.
    struct ContextSpeedLimit {
        limit: f32,
    }

    impl SlipEvaluator for ContextSpeedLimit {
        fn evaluate(&mut self, plans: &[f32], count: usize, slip: &mut [f32]) -> Result<()> {
            for (i, row) in plans.chunks_exact(6).enumerate().take(count * 10) {
                let speed = row[..3].iter().map(|v| v * v).sum::<f32>().sqrt();
                slip[i] = if speed > self.limit { 0.8 } else { 0.2 };
            }
            Ok(())
        }
    }

    impl ContextualSlipModel for ContextSpeedLimit {
        fn set_context(&mut self, tactile: &[f32], robot: &[f32]) -> Result<()> {
            check_context(tactile, robot)?;
            self.limit = tactile[0];
            Ok(())
        }
        fn horizon(&self) -> usize {
            10
        }
    }

    fn reference(speed: f32) -> Vec<f32> {
        (0..10)
            .flat_map(|_| [speed, 0.0, 0.0, 0.0, 0.0, 0.0])
            .collect()
    }

    #[test]
    fn follow_executes_the_projected_reference_where_step_would_bend() -> Result<()> {
        let basis = GaussianBasis::default();
        let config = OptimiserConfig {
            gentle_bends: false,
            ..OptimiserConfig::default()
        };
        let mut ctl = TrajectoryController::new(ContextSpeedLimit { limit: 0.0 }, &basis, config)?;
        let mut tactile = vec![0.27_f32; 480]; // the 0.3 m/s cruise is predicted to slip
        let robot = vec![0.0_f32; 60];
        let observed = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
        let bent = ctl.step(&tactile, &robot, &reference(0.3), &observed)?;
        assert!(bent.optimised && bent.accepted);
        let held = ctl.follow(&tactile, &robot, &reference(0.3), &observed)?;
        assert!(!held.optimised && !held.accepted && !held.feasible);
        assert_eq!((held.iterations, held.evaluations, held.rov), (0, 1, 0.0));
        // projected onto the bounds: 0.05 m/s per step from the observed 0.2 m/s
        assert!((held.command[0] - 0.25).abs() < 1e-6, "{:?}", held.command);
        assert!((held.plan[6] - 0.3).abs() < 1e-6);
        assert!(held.slip_prob.iter().skip(1).all(|&p| p > 0.5));
        // with gentle bends on, follow still reaches the reference as the bounds allow
        let gentle = OptimiserConfig {
            gentle_bends: true,
            ..OptimiserConfig::default()
        };
        let mut gentle =
            TrajectoryController::new(ContextSpeedLimit { limit: 0.0 }, &basis, gentle)?;
        let capped = gentle.step(&[1.0; 480], &robot, &reference(0.3), &observed)?;
        assert!(
            !capped.optimised && capped.command[0] < 0.25 - 1e-3,
            "{:?}",
            capped.command
        );
        let held = gentle.follow(&[1.0; 480], &robot, &reference(0.3), &observed)?;
        assert!((held.command[0] - 0.25).abs() < 1e-6, "{:?}", held.command);
        // its inputs are checked as step's
        tactile[0] = f32::NAN;
        assert!(
            ctl.follow(&tactile, &robot, &reference(0.3), &observed)
                .is_err()
        );
        assert!(
            ctl.follow(&tactile[..470], &robot, &reference(0.3), &observed)
                .is_err()
        );
        Ok(())
    }

    #[test]
    fn fast_path_then_optimisation() -> Result<()> {
        let basis = GaussianBasis::default();
        // The budget of the evaluation count below (the default is the real-time 40 × 3).
        let config = OptimiserConfig {
            samples: 64,
            elites: 8,
            // The model calls a cruise unsafe; slowing it takes a deceleration the constant
            // reference does not have (tested on its own below).
            gentle_bends: false,
            ..OptimiserConfig::default()
        };
        let mut ctl = TrajectoryController::new(ContextSpeedLimit { limit: 0.0 }, &basis, config)?;
        let mut tactile = vec![1.0_f32; 480];
        let robot = vec![0.0_f32; 60];
        let observed = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0];
        let fast = ctl.step(&tactile, &robot, &reference(0.3), &observed)?;
        assert!(!fast.optimised && fast.feasible && fast.iterations == 0);
        assert_eq!(fast.plan, reference(0.3));
        assert_eq!(fast.command, [0.3, 0.0, 0.0, 0.0, 0.0, 0.0]);
        tactile[0] = 0.27; // reachable: the first step may slow by 0.05 m/s
        let slow = ctl.step(&tactile, &robot, &reference(0.3), &observed)?;
        assert!(slow.optimised && slow.feasible && slow.accepted, "{slow:?}");
        assert!(slow.command[0] <= 0.27 && slow.rov > 0.0);
        assert_eq!(slow.evaluations, 1 + 64 + 43 + 28);
        Ok(())
    }

    /// Every plan slips alike (0.8), however it bends: nothing is feasible and nothing is
    /// safer than the reference.
    struct AlwaysSlips;

    impl SlipEvaluator for AlwaysSlips {
        fn evaluate(&mut self, _: &[f32], count: usize, slip: &mut [f32]) -> Result<()> {
            slip[..count * 10].fill(0.8);
            Ok(())
        }
    }

    impl ContextualSlipModel for AlwaysSlips {
        fn set_context(&mut self, tactile: &[f32], robot: &[f32]) -> Result<()> {
            check_context(tactile, robot)
        }
        fn horizon(&self) -> usize {
            10
        }
    }

    #[test]
    fn a_bend_no_safer_than_the_reference_is_not_executed() -> Result<()> {
        let basis = GaussianBasis::default();
        let mut ctl = TrajectoryController::new(AlwaysSlips, &basis, OptimiserConfig::default())?;
        let (t, r) = (vec![1.0_f32; 480], vec![0.0_f32; 60]);
        let observed = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0];
        let res = ctl.step(&t, &r, &reference(0.3), &observed)?;
        assert!(res.optimised && !res.accepted && !res.feasible, "{res:?}");
        assert_eq!(res.plan, reference(0.3)); // the (projected) reference, unbent
        assert_eq!(res.rov, 0.0);
        assert!(res.iterations > 0);
        Ok(())
    }

    /// One step of a 0.3 m/s cruise predicted to slip above 0.27 m/s (slowing below the limit
    /// lowers the slip from 0.8 to 0.2) under `config`: whether a bend replaced the reference
    /// (when not, the plan must be the reference, unbent).
    fn cruise_bend_accepted(config: OptimiserConfig) -> Result<bool> {
        let basis = GaussianBasis::default();
        let (t, r) = (vec![0.27_f32; 480], vec![0.0_f32; 60]);
        let observed = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut ctl = TrajectoryController::new(ContextSpeedLimit { limit: 0.0 }, &basis, config)?;
        let res = ctl.step(&t, &r, &reference(0.3), &observed)?;
        if !res.accepted {
            assert_eq!(res.plan, reference(0.3), "{res:?}");
        }
        Ok(res.accepted)
    }

    #[test]
    fn the_reference_found_best_at_no_margin_is_not_reported_as_a_bend() -> Result<()> {
        // Every plan slips alike (the limit is below any speed): with no margin the search's
        // best is the unbent reference, which is executed but not a bend.
        let config = OptimiserConfig {
            min_risk_reduction: 0.0,
            gentle_bends: false,
            ..OptimiserConfig::default()
        };
        let basis = GaussianBasis::default();
        let (t, r) = (vec![-1.0_f32; 480], vec![0.0_f32; 60]);
        let observed = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut ctl = TrajectoryController::new(ContextSpeedLimit { limit: 0.0 }, &basis, config)?;
        let res = ctl.step(&t, &r, &reference(0.3), &observed)?;
        assert!(res.optimised && !res.accepted, "{res:?}");
        assert_eq!(res.plan, reference(0.3));
        Ok(())
    }

    #[test]
    fn a_bend_must_be_safer_by_the_margin() -> Result<()> {
        // Accepted at a margin of 0.5, refused at 0.7 (a reduction of 0.6 is not enough).
        for (margin, expect) in [(0.5, true), (0.7, false)] {
            let config = OptimiserConfig {
                min_risk_reduction: margin,
                gentle_bends: false,
                ..OptimiserConfig::default()
            };
            assert_eq!(cruise_bend_accepted(config)?, expect, "margin {margin}");
        }
        Ok(())
    }

    #[test]
    fn rejects_bad_inputs() -> Result<()> {
        let basis = GaussianBasis::default();
        let mut ctl = TrajectoryController::new(
            ContextSpeedLimit { limit: 1.0 },
            &basis,
            OptimiserConfig::default(),
        )?;
        let t = vec![1.0_f32; 480];
        let r = vec![0.0_f32; 60];
        let obs = [0.0_f32; 6];
        assert!(ctl.step(&t[..479], &r, &reference(0.1), &obs).is_err());
        assert!(ctl.step(&t, &r[..54], &reference(0.1), &obs).is_err());
        assert!(ctl.step(&t, &r, &reference(0.1)[..54], &obs).is_err());
        assert!(ctl.step(&t, &r, &reference(0.1), &obs[..5]).is_err());
        let mut nan = t.clone();
        nan[3] = f32::NAN;
        assert!(matches!(
            ctl.step(&nan, &r, &reference(0.1), &obs),
            Err(SlipMpcError::NonFinite { index: 3, .. })
        ));
        let wrong_horizon = GaussianBasis::new(3, 8, 0.015)?;
        assert!(
            TrajectoryController::new(
                ContextSpeedLimit { limit: 1.0 },
                &wrong_horizon,
                OptimiserConfig::default()
            )
            .is_err()
        );
        Ok(())
    }

    #[test]
    fn huge_finite_twists_are_errors_not_nan_commands() -> Result<()> {
        // 2e38 is finite in float32, but ρ = √(3 · (2e38)²) is not: the command was NaN.
        let basis = GaussianBasis::default();
        let mut ctl = TrajectoryController::new(
            ContextSpeedLimit { limit: 0.0 },
            &basis,
            OptimiserConfig::default(),
        )?;
        let t = vec![0.0_f32; 480];
        let r = vec![0.0_f32; 60];
        let obs = [0.0_f32; 6];
        let mut linear = vec![0.0_f32; 60];
        for row in linear.chunks_exact_mut(6) {
            row[0] = 3e38;
            row[1] = 3e38;
        }
        for (name, result) in [
            ("reference", ctl.step(&t, &r, &[2e38; 60], &obs)),
            ("reference", ctl.step(&t, &r, &linear, &obs)),
            (
                "observed",
                ctl.step(&t, &r, &reference(0.1), &[0.0, 0.0, 0.0, 0.0, 0.0, 1e30]),
            ),
            (
                "robot_context",
                ctl.step(&t, &linear, &reference(0.1), &obs),
            ),
            (
                "tactile_context",
                ctl.step(&[2e38; 480], &r, &reference(0.1), &obs),
            ),
        ] {
            assert!(
                matches!(&result, Err(SlipMpcError::InvalidParameter { name: n, .. }) if n == name),
                "{name}: {result:?}"
            );
        }
        // Bad-but-real values pass: a reference at 5 m/s (3 × the Panda's limit) optimises to
        // a finite plan.
        let fast = ctl.step(&t, &r, &reference(5.0), &obs)?;
        assert!(fast.optimised && fast.plan.iter().all(|v| v.is_finite()));
        Ok(())
    }

    #[test]
    fn a_non_finite_output_is_an_error() {
        let result = StepResult {
            command: [0.0; 6],
            plan: vec![0.0; 60],
            slip_prob: vec![0.0; 10],
            rov: f64::NAN,
            iterations: 0,
            evaluations: 1,
            feasible: true,
            optimised: false,
            accepted: false,
            elapsed_ms: 0.0,
            inference_ms: 0.0,
        };
        assert!(checked(result.clone()).is_err());
        let mut plan = result;
        plan.rov = 0.0;
        assert!(checked(plan.clone()).is_ok());
        plan.plan[7] = f32::INFINITY;
        assert!(
            matches!(checked(plan), Err(SlipMpcError::NonFinite { what, index: 7, .. }) if what == "step output plan")
        );
    }

    #[test]
    fn a_bend_that_accelerates_harder_than_the_reference_is_not_executed() -> Result<()> {
        // Slowing the cruise is safer by the models but takes a deceleration the reference
        // does not have, so no gentle bend exists.
        for (gentle_bends, expect) in [(false, true), (true, false)] {
            let config = OptimiserConfig {
                gentle_bends,
                ..OptimiserConfig::default()
            };
            assert_eq!(
                cruise_bend_accepted(config)?,
                expect,
                "gentle {gentle_bends}"
            );
        }
        Ok(())
    }

    #[test]
    fn a_gentle_bend_is_executed() -> Result<()> {
        // From rest, a ramp of 0.05 m/s per step (the bound) to 0.25 m/s, predicted to slip
        // above 0.24 m/s: a gentler ramp to below the limit is found and executed.
        let basis = GaussianBasis::default();
        let ramp: Vec<f32> = (0..10)
            .flat_map(|k| [(0.05 * (k + 1) as f32).min(0.25), 0.0, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let (mut t, r) = (vec![0.0_f32; 480], vec![0.0_f32; 60]);
        t[0] = 0.24;
        let config = OptimiserConfig {
            samples: 64,
            elites: 8,
            gentle_bends: true,
            ..OptimiserConfig::default()
        };
        let mut ctl = TrajectoryController::new(ContextSpeedLimit { limit: 0.0 }, &basis, config)?;
        let observed = [0.0; 6];
        let res = ctl.step(&t, &r, &ramp, &observed)?;
        assert!(res.accepted && res.feasible, "{res:?}");
        // Within the caps: the ramp's 0.05 m/s per step (with the slack), and the floor for
        // the angular part the ramp does not plan.
        let [lin, ang] = crate::optimiser::peak_change(&res.plan, &observed);
        let slack = 1.0 + crate::optimiser::GENTLE_SLACK;
        assert!(lin <= 0.05 * slack + 1e-6, "{lin}");
        assert!(
            ang <= crate::optimiser::GENTLE_FLOOR * 0.4 / 3.0 + 1e-6,
            "{ang}"
        );
        assert!(res.plan.chunks_exact(6).all(|row| row[0] <= 0.24));
        Ok(())
    }
}
