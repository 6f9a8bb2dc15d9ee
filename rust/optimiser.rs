//! Feasibility-first iCEM over the basis weights.
//!
//! Decision variable: a weight matrix `w` (`n × 6`) whose residual `ζ = wᵀΦ` bends the
//! reference in spherical coordinates ([`crate::modulation`]). Problem (paper eq. 10):
//! minimise `‖ζ‖²` subject to predicted slip below the threshold at every horizon step and the
//! per-step acceleration bounds. The bounds are enforced by projecting every candidate
//! ([`crate::projection`]) before it is evaluated; the slip constraint by ranking.
//!
//! The sampler is iCEM (Pinneri et al., 2020) cut to what matters at ~100 evaluations per
//! control step: coloured noise across the basis functions (smooth residuals), elites carried
//! from one iteration to the next without re-evaluation, a warm start from the previous step's
//! solution shifted one control step, and a population that shrinks over the iterations.
//! Candidates are ranked feasibility-first: feasible ones (all `p_k < threshold`) by `‖ζ‖²`,
//! then infeasible ones by their mean predicted slip.
//!
//! The optimiser is generic over a [`SlipEvaluator`], so it is tested without ONNX.

use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::TWIST_DIM;
use crate::basis::GaussianBasis;
use crate::error::{Result, SlipMpcError, ensure_finite};
use crate::modulation::{Modulator, batch_values};
use crate::projection::AccelerationBounds;

/// What the optimiser needs from a forward model: predicted slip per step for a batch of
/// executed trajectories.
pub trait SlipEvaluator {
    /// Writes the slip probability of every horizon step of each plan into `slip_prob`.
    ///
    /// `plans` is `[count][horizon][6]` executed twists (m/s, rad/s); `slip_prob` is
    /// `[count][horizon]`. All `count` plans are evaluated in one batch.
    fn evaluate(&mut self, plans: &[f32], count: usize, slip_prob: &mut [f32]) -> Result<()>;
}

/// Optimiser settings. All sizes are per control step.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimiserConfig {
    /// Population of the first iteration.
    pub samples: usize,
    /// Iterations per control step.
    pub iterations: usize,
    /// Elites that set the next sampling distribution.
    pub elites: usize,
    /// The population is divided by this factor each iteration (iCEM's γ; ≥ 1).
    pub shrink: f64,
    /// Fraction of the elites carried into the next iteration without re-evaluation.
    pub keep_elites: f64,
    /// Noise colour β across the basis functions: 0 white, 2 Brownian (smoother residuals).
    pub noise_colour: f64,
    /// Initial standard deviation of each weight column, in the units of the spherical
    /// coordinate it modulates: `[ρ_v (m/s), θ_v, φ_v (rad), ρ_w (rad/s), θ_w, φ_w (rad)]`.
    pub initial_std: [f64; 6],
    /// Lower bound on the sampling spread, as a fraction of `initial_std`.
    pub min_std_fraction: f64,
    /// Weight of the previous distribution in the update (iCEM's momentum α).
    pub momentum: f64,
    /// A step is predicted to slip when its probability is ≥ this.
    pub threshold: f64,
    /// Per-step twist change bounds `lb < 0` (m/s, rad/s per control step).
    pub lower: [f64; 6],
    /// Per-step twist change bounds `ub > 0`.
    pub upper: [f64; 6],
    /// Start the next step's search from this step's solution shifted one step.
    pub warm_start: bool,
    /// Seed of the sampler.
    pub seed: u64,
    /// κ of an ensemble's upper bound on slip, `mean + κ·std` of its members (models without
    /// an ensemble have no spread, so it does not act on them).
    pub uncertainty: f64,
    /// How much lower a bent plan's predicted slip (its largest over the horizon) must be than
    /// the reference's for the controller to execute it instead of the reference.
    pub min_risk_reduction: f64,
    /// Plans never accelerate the hand much harder than the reference plans to: every
    /// candidate's twist change per step, and the projected reference's, is capped as a norm
    /// (linear and angular apart) at the reference's own largest change over the horizon, its
    /// change since the last step included ([`Optimiser::gentle_caps`]). The grasp's load is
    /// the object's inertia times the hand's acceleration (and gravity), so neither a bend nor
    /// the return to the reference after one loads it harder than the plan would, whatever the
    /// learned models predict.
    pub gentle_bends: bool,
    /// Whether a bend may make the hand faster than the reference: off, every candidate's
    /// linear speed is capped at the reference's, step by step ([`cap_at_reference_speed`]),
    /// before the projection onto the bounds (which still lets a hand already faster than the
    /// reference brake at the bounds). Bends then change the plan's timing by slowing it only: a hand that runs ahead of the
    /// plan carries speed past where the plan stops and must brake at the bounds or be pulled
    /// back, loads the plan itself avoids.
    pub hasten: bool,
}

/// Most candidates per iteration: 1000× a real-time budget, and the most whose buffers (and
/// ONNX Runtime's batch) are safe to allocate; beyond it a size error, not an allocation abort.
pub const MAX_SAMPLES: usize = 65_536;
/// Most iterations per step.
pub const MAX_ITERATIONS: usize = 1_000;

/// The default bound on the angular twist change per control step, rad/s.
const ANGULAR_STEP: f64 = 0.4 / 3.0;

/// `v` as an error message shows it: plain for everyday magnitudes, in exponent form for very
/// small or large ones (`5e-324`, not 324 digits).
fn readable(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e6).contains(&v.abs()) {
        v.to_string()
    } else {
        format!("{v:e}")
    }
}

impl Default for OptimiserConfig {
    fn default() -> Self {
        Self {
            // 40 × 3 (86 rollouts with the reference check): a full optimisation of the
            // paper-size int8 models in 9-15 ms, under a third of the control period; in closed
            // loop 64 × 3 turns the objects a little less at 1.4× the time, two iterations more
            // (docs/performance.md#closed-loop-budget).
            samples: 40,
            iterations: 3,
            elites: 5,
            shrink: 1.5,
            keep_elites: 0.3,
            noise_colour: 2.0,
            // Narrow: wide searches find plans the learned models wrongly call slip-free
            // (closed-loop tuning on training objects, docs/results/tuning/tune.md).
            initial_std: [0.03, 0.05, 0.05, 0.03, 0.05, 0.05],
            min_std_fraction: 0.05,
            momentum: 0.1,
            threshold: 0.5,
            // Twist change per 50 ms control step: 0.05 m/s = 1 m/s² and 0.4/3 rad/s =
            // 2.7 rad/s², well inside the Panda's Cartesian limits (13 m/s², 25 rad/s²); chosen
            // on training objects (docs/results/tuning/tune.md).
            lower: [
                -0.05,
                -0.05,
                -0.05,
                -ANGULAR_STEP,
                -ANGULAR_STEP,
                -ANGULAR_STEP,
            ],
            upper: [0.05, 0.05, 0.05, ANGULAR_STEP, ANGULAR_STEP, ANGULAR_STEP],
            // Off: a warm start carries the last step's bend into steps that may not need it;
            // the tuned closed-loop setting runs without (docs/results/tuning/tune.md).
            warm_start: false,
            seed: 0,
            uncertainty: 1.0,
            // The best margin of the tuning grid on the training objects with the shipped defaults
            // (int8, 40 samples; docs/results/tuning/tune.md). Small, since a bend that slows the
            // hand no longer has to be caught up (the closed loop's plan clock).
            min_risk_reduction: 0.05,
            // On for both trajectory controllers, with `hasten` off: together they turn the
            // training objects least of the tuning grid; the cap on speed also finishes the
            // proactive controller's motions sooner (the reactive one's later, at less slip;
            // docs/results/tuning/tune.md).
            gentle_bends: true,
            hasten: false,
        }
    }
}

impl OptimiserConfig {
    /// Checks every field, naming the first bad one and what is allowed.
    pub fn validate(&self) -> Result<()> {
        let count = |name: &str, v: usize, max: usize| {
            if (1..=max).contains(&v) {
                Ok(())
            } else {
                Err(SlipMpcError::parameter(
                    name,
                    format!("must be in [1, {max}]"),
                    v,
                ))
            }
        };
        count("samples", self.samples, MAX_SAMPLES)?;
        count("iterations", self.iterations, MAX_ITERATIONS)?;
        count("elites", self.elites, MAX_SAMPLES)?;
        if self.elites > self.samples {
            return Err(SlipMpcError::parameter(
                "elites",
                format!("must be ≤ samples ({})", self.samples),
                self.elites,
            ));
        }
        let in_range = |name: &str, v: f64, lo: f64, hi: f64, text: &str| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(SlipMpcError::parameter(name, text, readable(v)))
            }
        };
        in_range("shrink", self.shrink, 1.0, 100.0, "must be in [1, 100]")?;
        in_range(
            "keep_elites",
            self.keep_elites,
            0.0,
            1.0,
            "must be in [0, 1]",
        )?;
        in_range(
            "noise_colour",
            self.noise_colour,
            0.0,
            6.0,
            "must be in [0, 6]",
        )?;
        in_range(
            "min_std_fraction",
            self.min_std_fraction,
            0.0,
            1.0,
            "must be in [0, 1]",
        )?;
        in_range(
            "momentum",
            self.momentum,
            0.0,
            0.999,
            "must be in [0, 0.999]",
        )?;
        in_range(
            "threshold",
            self.threshold,
            1e-6,
            1.0,
            "must be in [1e-6, 1]",
        )?;
        in_range(
            "uncertainty",
            self.uncertainty,
            0.0,
            10.0,
            "must be in [0, 10]",
        )?;
        in_range(
            "min_risk_reduction",
            self.min_risk_reduction,
            0.0,
            1.0,
            "must be in [0, 1]",
        )?;
        for (j, &s) in self.initial_std.iter().enumerate() {
            in_range(
                "initial_std",
                s,
                0.0,
                100.0,
                &format!("every component must be in [0, 100] (component {j})"),
            )?;
        }
        // A zero component leaves that coordinate as planned; all six zero would sample the
        // reference alone, a search that cannot find anything.
        if self.initial_std.iter().all(|&s| s == 0.0) {
            return Err(SlipMpcError::parameter(
                "initial_std",
                "must have at least one component > 0 (all zero samples only the reference)",
                "[0, 0, 0, 0, 0, 0]",
            ));
        }
        self.validate_bounds()
    }

    /// Checks `lower` and `upper`.
    fn validate_bounds(&self) -> Result<()> {
        // Finite, and within the f32 the optimiser projects in: AccelerationBounds takes ±inf
        // as "no bound", which a config must not switch on by accident (`lower=-inf`).
        for (name, bound) in [("lower", &self.lower), ("upper", &self.upper)] {
            if let Some(j) = bound
                .iter()
                .position(|b| !(b.is_finite() && b.abs() <= f64::from(f32::MAX)))
            {
                return Err(SlipMpcError::parameter(
                    name,
                    format!("every component must be finite, within ±3.4e38 (component {j})"),
                    readable(bound[j]),
                ));
            }
        }
        // Checked here rather than by AccelerationBounds, whose errors name them `lb` and `ub`;
        // in the f32 the optimiser projects in, where -1e-50 is -0.
        for (name, bound, below) in [("lower", &self.lower, true), ("upper", &self.upper, false)] {
            #[allow(clippy::cast_possible_truncation)] // within ±f32::MAX, checked above
            let signed = |b: f64| {
                let b = b as f32;
                if below { b < 0.0 } else { b > 0.0 }
            };
            if let Some(j) = bound.iter().position(|&b| !signed(b)) {
                let sign = if below { "<" } else { ">" };
                return Err(SlipMpcError::parameter(
                    name,
                    format!("every component must be {sign} 0 in f32 (component {j})"),
                    readable(bound[j]),
                ));
            }
        }
        AccelerationBounds::new(self.lower, self.upper)?;
        Ok(())
    }

    /// Population of iteration `i`: `samples / shrink^i`, never below `elites`.
    pub fn population(&self, iteration: usize) -> usize {
        let n = (self.samples as f64 / self.shrink.powi(iteration as i32)).round() as usize;
        n.max(self.elites)
    }
}

/// The outcome of one optimisation.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Best weights `[n][6]`.
    pub weights: Vec<f32>,
    /// Its executed (projected) trajectory `[c][6]`.
    pub plan: Vec<f32>,
    /// Its predicted slip probability per step `[c]`.
    pub slip_prob: Vec<f32>,
    /// `‖ζ‖²` of the best candidate (the objective at the last iteration, ROV).
    pub objective: f64,
    /// Whether the best candidate is predicted slip-free at every step.
    pub feasible: bool,
    /// Iterations run.
    pub iterations: usize,
    /// Candidates evaluated.
    pub evaluations: usize,
}

/// Scales each step's linear twist of `plan` (`[c][6]`) down to the linear speed of the same
/// step of `reference` where it is faster; angular twists and slower steps are left as they are.
pub fn cap_at_reference_speed(plan: &mut [f32], reference: &[f32]) {
    for (p, r) in plan
        .chunks_exact_mut(TWIST_DIM)
        .zip(reference.chunks_exact(TWIST_DIM))
    {
        // Squared speeds first: most steps are not capped, and need no square root.
        let speed2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        let cap2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
        if speed2 > cap2 {
            let k = cap2.sqrt() / speed2.sqrt();
            p[..3].iter_mut().for_each(|v| *v *= k);
        }
    }
}

/// Probes of the best feasible candidate per iteration: three uniform shrinks towards the
/// reference, each of the six weight columns (twist coordinates) shrunk on its own, and each
/// basis function's row shrunk on its own (the last `n` probes).
const UNIFORM_PROBES: [f32; 3] = [0.9, 0.75, 0.5];
const PART_SHRINK: f32 = 0.7;

/// The factor probe `p` applies to weight `(k, j)`.
fn probe_factor(p: usize, k: usize, j: usize) -> f32 {
    let u = UNIFORM_PROBES.len();
    if let Some(&f) = UNIFORM_PROBES.get(p) {
        f
    } else if p < u + TWIST_DIM {
        if p - u == j { PART_SHRINK } else { 1.0 }
    } else if p - u - TWIST_DIM == k {
        PART_SHRINK
    } else {
        1.0
    }
}

#[derive(Debug, Clone, Copy)]
struct Score {
    feasible: bool,
    objective: f64,
    mean_slip: f64,
}

impl Score {
    /// Feasible first by objective; then by mean predicted slip; ties by objective.
    fn key(&self) -> (u8, f64, f64) {
        if self.feasible {
            (0, self.objective, 0.0)
        } else {
            (1, self.mean_slip, self.objective)
        }
    }

    fn better_than(&self, other: &Self) -> bool {
        self.key()
            .partial_cmp(&other.key())
            .is_some_and(std::cmp::Ordering::is_lt)
    }
}

#[derive(Debug, Clone)]
struct Elite {
    weights: Vec<f32>,
    score: Score,
}

/// Slack of the gentle caps over the reference's planned change: the arm's tracking error, as
/// the first step is measured from the observed twist, not the last command.
pub const GENTLE_SLACK: f32 = 0.25;
/// The gentle caps' floor, a fraction of the smallest acceleration bound of each part.
pub const GENTLE_FLOOR: f32 = 0.2;

/// The largest twist change per control step of `plan` (`[c][6]`), the first measured from
/// `observed`: `[linear (m/s), angular (rad/s)]`, each the norm of its three components.
pub fn peak_change(plan: &[f32], observed: &[f32; 6]) -> [f32; 2] {
    let mut previous = observed;
    let mut peak = [0.0_f32; 2];
    for row in plan.chunks_exact(TWIST_DIM) {
        for (part, p) in peak.iter_mut().enumerate() {
            let d = (0..3)
                .map(|j| {
                    let k = 3 * part + j;
                    (row[k] - previous[k]).powi(2)
                })
                .sum::<f32>()
                .sqrt();
            *p = p.max(d);
        }
        previous = row.try_into().unwrap_or(previous);
    }
    peak
}

/// Sampling optimiser with buffers sized once for the largest population.
#[derive(Debug)]
pub struct Optimiser {
    config: OptimiserConfig,
    /// With gentle bends, the caps of every plan's changes in the current step.
    change_caps: Option<[f32; 2]>,
    /// The first row of the last step's reference, for the change it plans into this one.
    last_reference: Option<[f32; 6]>,
    /// The first row of this step's reference.
    this_reference: Option<[f32; 6]>,
    bounds: AccelerationBounds<f32>,
    modulator: Modulator<f32>,
    n_basis: usize,
    horizon: usize,
    /// `w ↦ w'` whose residual is `ζ` advanced by one control step (last step held), `[n][n]`.
    shift: Vec<f64>,
    /// Spectral amplitudes of the coloured noise, per frequency.
    noise_amplitude: Vec<f64>,
    /// The noise's Fourier coefficients for one column, one per frequency (scratch).
    noise_coeffs: Vec<(f64, f64)>,
    rng: Xoshiro256PlusPlus,
    previous: Option<Vec<f32>>,
    weights: Vec<f32>,
    plans: Vec<f32>,
    slip: Vec<f32>,
    scores: Vec<Score>,
    order: Vec<usize>,
}

impl Optimiser {
    /// An optimiser for `basis` with `config` (validated).
    pub fn new(basis: &GaussianBasis, config: OptimiserConfig) -> Result<Self> {
        config.validate()?;
        let n = basis.n_basis();
        let c = basis.horizon();
        let bounds = AccelerationBounds::new(
            config.lower.map(|v| v as f32),
            config.upper.map(|v| v as f32),
        )?;
        let capacity = config.samples + config.elites;
        // Each within its limit, samples, elites, horizon and basis could still ask for more
        // than can be allocated together.
        let plan_values = batch_values("samples + elites", "plans", capacity, c * TWIST_DIM)?;
        let weight_values = batch_values("samples + elites", "weights", capacity, n * TWIST_DIM)?;
        let rng = Xoshiro256PlusPlus::seed_from_u64(config.seed);
        Ok(Self {
            modulator: Modulator::new(basis, &vec![0.0_f32; c * TWIST_DIM])?,
            shift: shift_matrix(basis),
            noise_amplitude: noise_amplitudes(n, config.noise_colour),
            noise_coeffs: vec![(0.0, 0.0); n / 2 + 1],
            bounds,
            change_caps: None,
            last_reference: None,
            this_reference: None,
            n_basis: n,
            horizon: c,
            rng,
            previous: None,
            weights: vec![0.0; weight_values],
            plans: vec![0.0; plan_values],
            slip: vec![0.0; capacity * c],
            scores: Vec::with_capacity(capacity),
            order: Vec::with_capacity(capacity),
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &OptimiserConfig {
        &self.config
    }

    /// The acceleration bounds every plan is projected onto.
    pub fn bounds(&self) -> &AccelerationBounds<f32> {
        &self.bounds
    }

    /// Horizon `c`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Forgets the warm start and re-seeds the sampler: the next call behaves like the first.
    pub fn reset(&mut self) {
        self.previous = None;
        self.last_reference = None;
        self.this_reference = None;
        self.rng = Xoshiro256PlusPlus::seed_from_u64(self.config.seed);
    }

    /// Forgets only the warm start (the next step starts from the unmodified reference).
    pub fn clear_warm_start(&mut self) {
        self.previous = None;
    }

    /// With gentle bends, the caps `[m/s, rad/s]` per step of every plan's changes for
    /// `reference` (`[c][6]`): its largest change between consecutive rows, and from the last
    /// step's reference to its first row, with [`GENTLE_SLACK`] for the arm's tracking error
    /// (the first step is measured from the observed twist), and never below
    /// [`GENTLE_FLOOR`] of the bounds, so that a hand behind a cruise can still return to it.
    /// `None` without gentle bends.
    pub fn gentle_caps(&self, reference: &[f32]) -> Option<[f32; 2]> {
        if !self.config.gentle_bends || reference.len() < TWIST_DIM {
            return None;
        }
        let first: [f32; 6] = reference[..TWIST_DIM].try_into().ok()?;
        let mut peak = peak_change(&reference[TWIST_DIM..], &first);
        if let Some(last) = &self.last_reference {
            let into = peak_change(&first, last);
            peak = [peak[0].max(into[0]), peak[1].max(into[1])];
        }
        let floor = |part: usize| {
            (3 * part..3 * part + 3)
                .map(|j| self.bounds.upper()[j].min(-self.bounds.lower()[j]))
                .fold(f32::INFINITY, f32::min)
                * GENTLE_FLOOR
        };
        Some([
            (peak[0] * (1.0 + GENTLE_SLACK)).max(floor(0)),
            (peak[1] * (1.0 + GENTLE_SLACK)).max(floor(1)),
        ])
    }

    /// The reference projected onto the bounds from `observed` (with gentle bends, also onto
    /// [`Self::gentle_caps`]), `[c][6]`: what the fast path executes. Call once per control
    /// step, before [`Self::optimise`]: it records the reference for the next step's caps.
    pub fn projected_reference(
        &mut self,
        reference: &[f32],
        observed: &[f32; 6],
    ) -> Result<Vec<f32>> {
        self.record_reference(reference)?;
        let mut plan = reference.to_vec();
        match self.change_caps {
            Some(caps) => self
                .bounds
                .project_capped_in_place(&mut plan, observed, caps),
            None => self.bounds.project_in_place(&mut plan, observed),
        }
        Ok(plan)
    }

    /// The reference projected onto the bounds only, never onto the gentle caps, `[c][6]`:
    /// what the controller's `follow` executes (with no bend to be gentle about, the hand
    /// reaches the reference as fast as the bounds allow; capped, a hand still turning when
    /// the plan has ended overshot the goal). Records the reference as
    /// [`Self::projected_reference`] does.
    pub fn bounded_reference(
        &mut self,
        reference: &[f32],
        observed: &[f32; 6],
    ) -> Result<Vec<f32>> {
        self.record_reference(reference)?;
        let mut plan = reference.to_vec();
        self.bounds.project_in_place(&mut plan, observed);
        Ok(plan)
    }

    /// Sets `reference` as the one to modulate and keeps its first row for the next step's
    /// gentle caps, which it computes.
    fn record_reference(&mut self, reference: &[f32]) -> Result<()> {
        self.modulator.set_reference(reference)?;
        self.last_reference = self.this_reference.take();
        self.this_reference = reference[..TWIST_DIM].try_into().ok();
        self.change_caps = self.gentle_caps(reference);
        Ok(())
    }

    /// Searches weights for `reference` (`[c][6]`) from the `observed` twist.
    pub fn optimise<E: SlipEvaluator>(
        &mut self,
        evaluator: &mut E,
        reference: &[f32],
        observed: &[f32; 6],
    ) -> Result<Solution> {
        ensure_finite("observed", observed)?;
        self.modulator.set_reference(reference)?;
        self.change_caps = self.gentle_caps(reference);
        let n = self.n_basis;
        let c = self.horizon;
        let wl = n * TWIST_DIM;
        let tl = c * TWIST_DIM;
        let cfg = self.config.clone();
        let std0: Vec<f64> = (0..wl).map(|i| cfg.initial_std[i % TWIST_DIM]).collect();
        let mut mean: Vec<f64> = match (&self.previous, cfg.warm_start) {
            (Some(prev), true) => self.shifted(prev),
            _ => vec![0.0; wl],
        };
        let mut std = std0.clone();
        let mut kept: Vec<Elite> = Vec::new();
        let mut best: Option<(Elite, Vec<f32>, Vec<f32>)> = None;
        let mut evaluations = 0;
        for iteration in 0..cfg.iterations {
            let count = cfg.population(iteration);
            // Candidate 0 is the distribution's mean: at the first iteration that is the warm
            // start, at the last the refined mean (iCEM adds it there too).
            // Then probes of the best feasible candidate so far shrunk towards the reference:
            // the objective is a quadratic about w = 0, so these walk to the feasibility
            // boundary along cheap directions, which random samples rarely hit.
            let anchor: Option<Vec<f32>> = match &best {
                Some((e, _, _)) if e.score.feasible => Some(e.weights.clone()),
                _ if iteration == 0 && mean.iter().any(|&m| m != 0.0) => {
                    Some(mean.iter().map(|&m| m as f32).collect())
                }
                _ => None,
            };
            self.fill_population(iteration, count, &mean, &std, anchor.as_deref());
            self.evaluate_population(evaluator, count, observed)?;
            evaluations += count;
            // The best of this iteration, with its plan (elites kept from earlier iterations
            // were already compared when they were new).
            self.order.clear();
            self.order.extend(0..count);
            let scores = &self.scores;
            self.order.sort_by(|&a, &b| {
                scores[a]
                    .key()
                    .partial_cmp(&scores[b].key())
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
            let top = self.order[0];
            if best
                .as_ref()
                .is_none_or(|(e, _, _)| scores[top].better_than(&e.score))
            {
                best = Some((
                    Elite {
                        weights: self.weights[top * wl..(top + 1) * wl].to_vec(),
                        score: scores[top],
                    },
                    self.plans[top * tl..(top + 1) * tl].to_vec(),
                    self.slip[top * c..(top + 1) * c].to_vec(),
                ));
            }
            // Elites: this iteration's best merged with those kept from the last one.
            let mut pool: Vec<Elite> = self
                .order
                .iter()
                .take(cfg.elites)
                .map(|&i| Elite {
                    weights: self.weights[i * wl..(i + 1) * wl].to_vec(),
                    score: scores[i],
                })
                .collect();
            pool.append(&mut kept);
            pool.sort_by(|a, b| {
                a.score
                    .key()
                    .partial_cmp(&b.score.key())
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
            pool.truncate(cfg.elites);
            update_distribution(&pool, cfg.momentum, &mut mean, &mut std);
            for (s, &s0) in std.iter_mut().zip(&std0) {
                *s = s.max(s0 * cfg.min_std_fraction);
            }
            let keep = ((cfg.elites as f64) * cfg.keep_elites).ceil() as usize;
            pool.truncate(keep);
            kept = pool;
        }
        let Some((elite, plan, slip_prob)) = best else {
            return Err(SlipMpcError::parameter("iterations", "must be ≥ 1", 0));
        };
        self.previous = Some(elite.weights.clone());
        Ok(Solution {
            weights: elite.weights,
            plan,
            slip_prob,
            objective: elite.score.objective,
            feasible: elite.score.feasible,
            iterations: cfg.iterations,
            evaluations,
        })
    }

    /// Writes `count` candidates into the weight buffer: the mean (first and last iteration),
    /// probes of `anchor`, then coloured samples about `mean` with spread `std`.
    fn fill_population(
        &mut self,
        iteration: usize,
        count: usize,
        mean: &[f64],
        std: &[f64],
        anchor: Option<&[f32]>,
    ) {
        let n = self.n_basis;
        let wl = n * TWIST_DIM;
        let probes = UNIFORM_PROBES.len() + TWIST_DIM + n;
        let last = iteration + 1 == self.config.iterations;
        for i in 0..count {
            let w = &mut self.weights[i * wl..(i + 1) * wl];
            let probe = i.wrapping_sub(1);
            if i == 0 && (iteration == 0 || last) {
                for (wk, &m) in w.iter_mut().zip(mean) {
                    *wk = m as f32;
                }
            } else if let (Some(a), true) = (anchor, probe < probes && count > 2 * probes) {
                for (idx, (wk, &v)) in w.iter_mut().zip(a).enumerate() {
                    *wk = v * probe_factor(probe, idx / TWIST_DIM, idx % TWIST_DIM);
                }
            } else {
                let amplitude = &self.noise_amplitude;
                let coeffs = &mut self.noise_coeffs;
                sample_coloured(&mut self.rng, amplitude, coeffs, n, mean, std, w);
            }
        }
    }

    /// Modulates, projects and evaluates the first `count` candidates in one batch, and
    /// scores them into `self.scores`.
    fn evaluate_population<E: SlipEvaluator>(
        &mut self,
        evaluator: &mut E,
        count: usize,
        observed: &[f32; 6],
    ) -> Result<()> {
        let c = self.horizon;
        let wl = self.n_basis * TWIST_DIM;
        let tl = c * TWIST_DIM;
        let weights = &self.weights[..count * wl];
        let plans = &mut self.plans[..count * tl];
        self.modulator.modulate_batch_into(weights, plans)?;
        if !self.config.hasten {
            let reference = self.modulator.reference();
            for plan in plans.chunks_exact_mut(tl) {
                cap_at_reference_speed(plan, reference);
            }
        }
        match self.change_caps {
            Some(caps) => {
                for plan in plans.chunks_exact_mut(tl) {
                    self.bounds.project_capped_in_place(plan, observed, caps);
                }
            }
            None => {
                self.bounds.project_batch_in_place(plans, c, observed)?;
            }
        }
        let slip = &mut self.slip[..count * c];
        evaluator.evaluate(plans, count, slip)?;
        ensure_probabilities(slip)?;
        let threshold = self.config.threshold;
        self.scores.clear();
        for (p, w) in slip.chunks_exact(c).zip(weights.chunks_exact(wl)) {
            self.scores.push(Score {
                feasible: p.iter().all(|&v| f64::from(v) < threshold),
                objective: f64::from(self.modulator.residual_norm_sq_unchecked(w)),
                mean_slip: p.iter().map(|&v| f64::from(v)).sum::<f64>() / c as f64,
            });
        }
        Ok(())
    }

    fn shifted(&self, previous: &[f32]) -> Vec<f64> {
        let n = self.n_basis;
        let mut out = vec![0.0; n * TWIST_DIM];
        for a in 0..n {
            for b in 0..n {
                let s = self.shift[a * n + b];
                for j in 0..TWIST_DIM {
                    out[a * TWIST_DIM + j] += s * f64::from(previous[b * TWIST_DIM + j]);
                }
            }
        }
        out
    }
}

/// `S = (ΦΦᵀ)⁺ Φ D Φᵀ`, with `D` advancing a residual by one step (last value held): the
/// least-squares weights of the shifted residual.
fn shift_matrix(basis: &GaussianBasis) -> Vec<f64> {
    let phi = basis.matrix();
    let c = basis.horizon();
    let n = basis.n_basis();
    let mut d = DMatrix::<f64>::zeros(c, c);
    for t in 0..c {
        d[(t, (t + 1).min(c - 1))] = 1.0;
    }
    let gram = phi * phi.transpose();
    let pinv = gram
        .clone()
        .pseudo_inverse(1e-12)
        .unwrap_or_else(|_| DMatrix::identity(n, n));
    let s = pinv * phi * d * phi.transpose();
    let mut out = Vec::with_capacity(n * n);
    for a in 0..n {
        for b in 0..n {
            out.push(s[(a, b)]);
        }
    }
    out
}

/// Amplitudes `f^(−β/2)` of the real DFT terms `m = 0..=n/2` (f₀ clamped to the lowest
/// frequency), normalised so that each sample has unit variance.
fn noise_amplitudes(n: usize, beta: f64) -> Vec<f64> {
    let terms = n / 2 + 1;
    let mut amp: Vec<f64> = (0..terms)
        .map(|m| {
            let f = (m.max(1) as f64) / n as f64;
            f.powf(-beta / 2.0)
        })
        .collect();
    let total: f64 = amp.iter().map(|a| a * a).sum();
    let norm = total.sqrt();
    for a in &mut amp {
        *a /= norm;
    }
    amp
}

/// Writes `mean + std ⊙ noise` into `out` (`[n][6]`), the noise coloured along the basis index
/// independently for each of the six columns. `coeffs` is scratch, one entry per amplitude.
fn sample_coloured(
    rng: &mut Xoshiro256PlusPlus,
    amplitude: &[f64],
    coeffs: &mut [(f64, f64)],
    n: usize,
    mean: &[f64],
    std: &[f64],
    out: &mut [f32],
) {
    debug_assert_eq!(coeffs.len(), amplitude.len());
    for j in 0..TWIST_DIM {
        // Every frequency: a fixed-size buffer of 8 dropped those above the 8th (n ≥ 16),
        // so the samples' variance fell below 1.
        for (coeff, &amp) in coeffs.iter_mut().zip(amplitude) {
            let a: f64 = StandardNormal.sample(rng);
            let b: f64 = StandardNormal.sample(rng);
            *coeff = (a * amp, b * amp);
        }
        for k in 0..n {
            let mut x = 0.0;
            for (m, &(a, b)) in coeffs.iter().enumerate() {
                let angle = std::f64::consts::TAU * (m * k) as f64 / n as f64;
                x += a * angle.cos() + b * angle.sin();
            }
            let i = k * TWIST_DIM + j;
            out[i] = (mean[i] + std[i] * x) as f32;
        }
    }
}

/// Fails unless every predicted slip probability is finite and in [0, 1]: a graph that
/// returns logits (its last sigmoid dropped) would otherwise decide feasibility on garbage.
pub fn ensure_probabilities(slip: &[f32]) -> Result<()> {
    if let Some(index) = slip.iter().position(|p| !p.is_finite()) {
        return Err(SlipMpcError::NonFinite {
            what: "predicted slip probability".to_owned(),
            index,
            value: format!("{:?}", slip[index]),
        });
    }
    // A little slack for rounding in quantised graphs.
    match slip
        .iter()
        .position(|&p| !(-1e-5..=1.0 + 1e-5).contains(&p))
    {
        None => Ok(()),
        Some(index) => Err(SlipMpcError::Runtime {
            reason: format!(
                "the slip model returned {} at flat index {index}, not a probability in [0, 1] \
                 (does its graph end in a sigmoid?)",
                slip[index]
            ),
        }),
    }
}

/// iCEM's update: elites' mean and standard deviation, blended with the previous ones by
/// `momentum`.
fn update_distribution(elites: &[Elite], momentum: f64, mean: &mut [f64], std: &mut [f64]) {
    if elites.is_empty() {
        return;
    }
    let k = elites.len() as f64;
    for i in 0..mean.len() {
        let m = elites.iter().map(|e| f64::from(e.weights[i])).sum::<f64>() / k;
        let v = elites
            .iter()
            .map(|e| (f64::from(e.weights[i]) - m).powi(2))
            .sum::<f64>()
            / k;
        mean[i] = momentum * mean[i] + (1.0 - momentum) * m;
        std[i] = momentum * std[i] + (1.0 - momentum) * v.sqrt();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn budgets_too_large_together_are_a_size_error() -> Result<()> {
        // Each setting within its limit, together 2¹⁷ plans × 4096 steps × 6 values.
        let basis = GaussianBasis::new(1_024, 4_096, 0.015)?;
        let config = OptimiserConfig {
            samples: MAX_SAMPLES,
            elites: MAX_SAMPLES,
            ..OptimiserConfig::default()
        };
        let e = Optimiser::new(&basis, config)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("samples + elites: at most 10922 plans of"),
            "{e}"
        );
        Ok(())
    }

    /// Slip is predicted at step k when the speed of the plan at step k exceeds `limit`.
    /// The minimal-deviation feasible answer slows the plan to `limit` where the reference
    /// is faster.
    struct SpeedLimit {
        limit: f32,
        calls: usize,
    }

    impl SlipEvaluator for SpeedLimit {
        fn evaluate(&mut self, plans: &[f32], count: usize, slip: &mut [f32]) -> Result<()> {
            self.calls += 1;
            for (i, row) in plans.chunks_exact(TWIST_DIM).enumerate().take(count * 10) {
                let speed = (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt();
                slip[i] = if speed > self.limit { 0.9 } else { 0.1 };
            }
            Ok(())
        }
    }

    fn constant_reference(speed: f32) -> Vec<f32> {
        (0..10)
            .flat_map(|_| [speed, 0.0, 0.0, 0.0, 0.0, 0.0])
            .collect()
    }

    #[test]
    fn finds_the_minimal_speed_reduction() -> std::result::Result<(), SlipMpcError> {
        // Reference 0.30 m/s everywhere; slip above 0.25 m/s. Minimal deviation: ρ_v residual
        // of −0.05 on every step, ‖ζ‖² = 10 · 0.05² = 0.025.
        let basis = GaussianBasis::default();
        let config = OptimiserConfig {
            samples: 128,
            iterations: 6,
            elites: 12,
            lower: [-1.0; 6],
            upper: [1.0; 6],
            warm_start: true,
            // The speed-limit model wants a cruise slowed, which takes a deceleration the
            // constant reference does not have: the search itself is under test here.
            gentle_bends: false,
            ..OptimiserConfig::default()
        };
        let mut opt = Optimiser::new(&basis, config)?;
        let mut eval = SpeedLimit {
            limit: 0.25,
            calls: 0,
        };
        let reference = constant_reference(0.3);
        let observed = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut solution = opt.optimise(&mut eval, &reference, &observed)?;
        // Warm-started steps refine it further.
        for _ in 0..4 {
            solution = opt.optimise(&mut eval, &reference, &observed)?;
        }
        assert!(solution.feasible);
        assert_eq!(eval.calls, 5 * 6);
        assert!(
            solution.objective < 0.025 * 1.3,
            "objective {} {:?}",
            solution.objective,
            solution.weights
        );
        for row in solution.plan.chunks_exact(6) {
            let speed = (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt();
            assert!(speed <= 0.25 + 1e-6 && speed > 0.2, "speed {speed}");
        }
        Ok(())
    }

    #[test]
    fn same_seed_same_result_and_reset_replays() -> std::result::Result<(), SlipMpcError> {
        let basis = GaussianBasis::default();
        let run = |opt: &mut Optimiser| -> std::result::Result<Vec<Solution>, SlipMpcError> {
            let mut eval = SpeedLimit {
                limit: 0.2,
                calls: 0,
            };
            let reference = constant_reference(0.3);
            (0..3)
                .map(|_| opt.optimise(&mut eval, &reference, &[0.3, 0.0, 0.0, 0.0, 0.0, 0.0]))
                .collect()
        };
        // A budget and a margin with which the speed-limit model's bends are found and
        // accepted, so that the seed shows in them.
        let config = OptimiserConfig {
            samples: 64,
            elites: 8,
            min_risk_reduction: 0.05,
            gentle_bends: false,
            ..OptimiserConfig::default()
        };
        let mut a = Optimiser::new(&basis, config.clone())?;
        let mut b = Optimiser::new(&basis, config.clone())?;
        let first = run(&mut a)?;
        assert_eq!(first, run(&mut b)?);
        a.reset();
        assert_eq!(first, run(&mut a)?);
        let mut other = Optimiser::new(&basis, OptimiserConfig { seed: 7, ..config })?;
        assert_ne!(first, run(&mut other)?);
        Ok(())
    }

    #[test]
    fn shift_advances_the_residual_one_step() {
        let basis = GaussianBasis::new(5, 10, 0.02);
        let Ok(basis) = basis else {
            unreachable!("valid basis")
        };
        let s = shift_matrix(&basis);
        // A residual that is constant in time stays constant (columns of Φ sum to 1).
        let n = 5;
        for a in 0..n {
            let row_sum: f64 = (0..n).map(|b| s[a * n + b]).sum();
            assert!((row_sum - 1.0).abs() < 1e-6, "row {a}: {row_sum}");
        }
    }

    #[test]
    fn coloured_noise_has_unit_variance() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        // n = 20 has 11 frequencies (an 8-term buffer lost 3 of them: white variance 0.73).
        for (n, beta) in [(3, 0.0), (3, 2.0), (20, 0.0), (20, 2.0)] {
            let amp = noise_amplitudes(n, beta);
            let mut coeffs = vec![(0.0, 0.0); amp.len()];
            let len = n * TWIST_DIM;
            let mut out = vec![0.0_f32; len];
            let mut sum_sq = vec![0.0_f64; len];
            let (mean, std) = (vec![0.0; len], vec![1.0; len]);
            let trials = 4000;
            for _ in 0..trials {
                sample_coloured(&mut rng, &amp, &mut coeffs, n, &mean, &std, &mut out);
                for (s, &v) in sum_sq.iter_mut().zip(&out) {
                    *s += f64::from(v).powi(2);
                }
            }
            for s in sum_sq {
                let var = s / f64::from(trials);
                assert!(
                    (var - 1.0).abs() < 0.1,
                    "n {n}, beta {beta}: variance {var}"
                );
            }
        }
    }

    #[test]
    fn caps_each_step_at_the_reference_speed() {
        let reference = [0.3, 0.4, 0.0, 0.1, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
        // Step 0 at twice the reference's 0.5 m/s, turned; step 1 slower than its 0.2 m/s.
        let mut plan = [0.0, 1.0, 0.0, 0.7, 0.0, 0.0, 0.1, 0.1, 0.0, 0.0, 0.0, 0.3];
        cap_at_reference_speed(&mut plan, &reference);
        assert!((plan[1] - 0.5).abs() < 1e-6 && plan[0] == 0.0 && plan[3] == 0.7);
        assert_eq!(plan[6..], [0.1, 0.1, 0.0, 0.0, 0.0, 0.3]);
    }

    /// Slips unless the hand is faster than `floor` at every step.
    struct SpeedFloor {
        floor: f32,
    }

    impl SlipEvaluator for SpeedFloor {
        fn evaluate(&mut self, plans: &[f32], count: usize, slip: &mut [f32]) -> Result<()> {
            for (i, row) in plans.chunks_exact(TWIST_DIM).enumerate().take(count * 10) {
                let speed = (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt();
                slip[i] = if speed > self.floor { 0.1 } else { 0.9 };
            }
            Ok(())
        }
    }

    #[test]
    fn bends_hasten_only_when_allowed() -> std::result::Result<(), SlipMpcError> {
        let basis = GaussianBasis::default();
        let reference = constant_reference(0.3);
        let observed = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0];
        for hasten in [false, true] {
            let config = OptimiserConfig {
                hasten,
                // The gentle caps would hold a constant reference's hand near its speed.
                gentle_bends: false,
                samples: 64,
                iterations: 4,
                ..OptimiserConfig::default()
            };
            let mut opt = Optimiser::new(&basis, config)?;
            let s = opt.optimise(&mut SpeedFloor { floor: 0.31 }, &reference, &observed)?;
            let fastest = s
                .plan
                .chunks_exact(TWIST_DIM)
                .map(|r| (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt())
                .fold(0.0_f32, f32::max);
            // Capped, no plan is faster than the reference, so none is predicted slip-free.
            assert_eq!(s.feasible, hasten, "hasten {hasten}: {s:?}");
            assert_eq!(
                fastest > 0.3 + 1e-6,
                hasten,
                "hasten {hasten}: fastest {fastest}"
            );
        }
        Ok(())
    }

    #[test]
    fn peak_change_of_a_hand_made_plan() {
        // From rest: +0.03 m/s in x, then +0.04 in y (norm 0.05 on the third step with the
        // x change), angular 0.1 rad/s about z once.
        let plan = [
            [0.03, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.03, 0.04, 0.0, 0.0, 0.0, 0.1],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.1],
        ]
        .concat();
        let [lin, ang] = peak_change(&plan, &[0.0; 6]);
        assert!((lin - 0.05).abs() < 1e-6, "{lin}");
        assert!((ang - 0.1).abs() < 1e-6, "{ang}");
        // Measured from the observed twist: starting at 0.03 m/s, the first step is no change.
        let [lin, _] = peak_change(&plan[..6], &[0.03, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(lin, 0.0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// With gentle bends neither the solution nor the projected reference changes the twist
        /// per step beyond the gentle caps, linear and angular, whatever the reference.
        #[test]
        fn a_gentle_solution_is_no_harder_than_the_reference(
            speeds in prop::collection::vec(0.0_f32..0.4, 10),
            turn in -0.3_f32..0.3,
            limit in 0.05_f32..0.35,
            seed in 0_u64..1000,
        ) {
            let basis = GaussianBasis::default();
            let config = OptimiserConfig { seed, gentle_bends: true, ..OptimiserConfig::default() };
            let fail = |e: SlipMpcError| TestCaseError::fail(e.to_string());
            let mut opt = Optimiser::new(&basis, config).map_err(fail)?;
            let reference: Vec<f32> = speeds
                .iter()
                .flat_map(|&v| [v, 0.5 * v, 0.0, 0.0, 0.0, turn])
                .collect();
            let observed = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0];
            let mut eval = SpeedLimit { limit, calls: 0 };
            let want = opt.gentle_caps(&reference).ok_or_else(|| fail(SlipMpcError::parameter("gentle_bends", "on", false)))?;
            let s = opt.optimise(&mut eval, &reference, &observed).map_err(fail)?;
            let projected = opt.projected_reference(&reference, &observed).map_err(fail)?;
            let got = peak_change(&s.plan, &observed);
            let fast = peak_change(&projected, &observed);
            prop_assert!(opt.bounds().holds(&s.plan, &observed, 1e-6));
            for part in 0..2 {
                prop_assert!(got[part] <= want[part] * (1.0 + 1e-5) + 1e-7, "{got:?} {want:?}");
                prop_assert!(fast[part] <= want[part] * (1.0 + 1e-5) + 1e-7, "{fast:?} {want:?}");
            }
        }
    }

    #[test]
    fn rejects_bad_config() {
        let basis = GaussianBasis::default();
        let bad = [
            OptimiserConfig {
                samples: 0,
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                elites: 100,
                ..OptimiserConfig::default()
            },
            // Sizes whose buffers would abort on allocation are errors.
            OptimiserConfig {
                samples: MAX_SAMPLES + 1,
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                samples: 1 << 62,
                elites: 1 << 62,
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                iterations: MAX_ITERATIONS + 1,
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                threshold: 0.0,
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                shrink: 0.5,
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                lower: [0.1; 6],
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                initial_std: [f64::NAN; 6],
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                initial_std: [0.0; 6],
                ..OptimiserConfig::default()
            },
            // ±inf turned the bound off; 1e300 became inf in f32.
            OptimiserConfig {
                lower: [f64::NEG_INFINITY; 6],
                ..OptimiserConfig::default()
            },
            OptimiserConfig {
                upper: [0.1, 0.1, 0.1, 0.1, 0.1, 1e300],
                ..OptimiserConfig::default()
            },
        ];
        for config in bad {
            assert!(matches!(
                Optimiser::new(&basis, config),
                Err(SlipMpcError::InvalidParameter { .. })
            ));
        }
    }

    #[test]
    fn config_errors_name_the_field_and_its_real_range() {
        let message = |config: OptimiserConfig| match config.validate() {
            Err(e) => e.to_string(),
            Ok(()) => String::from("accepted"),
        };
        let threshold = message(OptimiserConfig {
            threshold: 5e-324,
            ..OptimiserConfig::default()
        });
        assert!(
            threshold.contains("[1e-6, 1]") && threshold.contains("5e-324"),
            "{threshold}"
        );
        let momentum = message(OptimiserConfig {
            momentum: 0.9995,
            ..OptimiserConfig::default()
        });
        assert!(momentum.contains("[0, 0.999]"), "{momentum}");
        let lower = message(OptimiserConfig {
            lower: [0.1; 6],
            ..OptimiserConfig::default()
        });
        assert!(lower.contains("lower") && !lower.contains("lb"), "{lower}");
        let upper = message(OptimiserConfig {
            upper: [-0.1; 6],
            ..OptimiserConfig::default()
        });
        assert!(upper.contains("upper") && !upper.contains("ub"), "{upper}");
        // Zero in the optimiser's f32; and a huge bound is shown in exponent form.
        let tiny = message(OptimiserConfig {
            lower: [-1e-50; 6],
            ..OptimiserConfig::default()
        });
        assert!(
            tiny.starts_with("lower:") && tiny.contains("-1e-50"),
            "{tiny}"
        );
        let huge = message(OptimiserConfig {
            lower: [-1e300; 6],
            ..OptimiserConfig::default()
        });
        assert!(
            huge.starts_with("lower:") && huge.contains("-1e300"),
            "{huge}"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn plans_always_respect_the_bounds(
            reference in prop::collection::vec(-0.5_f32..0.5, 60),
            observed in prop::array::uniform6(-0.5_f32..0.5),
            limit in 0.05_f32..0.6,
            seed in any::<u64>(),
        ) {
            let basis = GaussianBasis::default();
            let config = OptimiserConfig { seed, samples: 32, elites: 4, ..OptimiserConfig::default() };
            let mut opt = Optimiser::new(&basis, config).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let mut eval = SpeedLimit { limit, calls: 0 };
            let s = opt.optimise(&mut eval, &reference, &observed).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(opt.bounds().holds(&s.plan, &observed, 1e-5));
            prop_assert!(s.plan.iter().all(|v| v.is_finite()));
            // The reported feasibility is the evaluator's verdict on the returned plan.
            let mut check = vec![0.0; 10];
            eval.evaluate(&s.plan, 1, &mut check).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(check.iter().all(|&p| p < 0.5), s.feasible);
            prop_assert_eq!(&check, &s.slip_prob);
        }
    }
}
