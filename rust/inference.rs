//! ONNX Runtime inference of the exported forward model and slip classifier.
//!
//! The runtime library is not linked: `ort`'s `load-dynamic` opens the `libonnxruntime.so.*`
//! that the `onnxruntime` wheel ships (the Python side finds it and passes the path). Sessions
//! run with a fixed intra-op thread count (default 1), one inter-op thread and spinning off,
//! so the simulation keeps a core.
//!
//! Two ways to evaluate candidates, both one batched call per model per optimiser iteration:
//!
//! * [`SplitSlipModel`] (`actp_encode.onnx` + `actp_rollout_slip.onnx`): the context half of
//!   ACTP is the same for every candidate, so it is encoded once per control step and only
//!   the rollout + classifier run per candidate.
//! * [`ContractSlipModel`] (`actp.onnx` + `slip_classifier.onnx`, the docs/DESIGN.md §4 contract):
//!   for models that come without the split graphs.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;
use ort::session::Session;
use ort::session::builder::{GraphOptimizationLevel, SessionBuilder};
use ort::value::{TensorRef, ValueType};

use crate::contract::{
    CONTEXT, GraphKind, Precision, SLIP_MEMBERS, STATE_NAMES, TACTILE_DIM, TWIST_DIM,
};
use crate::error::{Result, SlipMpcError, format_shape};
use crate::model_file::ModelFile;
use crate::optimiser::SlipEvaluator;

/// The environment, and the library it was loaded from (resolved: [`resolved`]).
static ENVIRONMENT: OnceLock<(Environment, PathBuf)> = OnceLock::new();

/// `library` as one name for one file: through links and `..`, or made absolute when it
/// cannot be resolved (a file removed since).
fn resolved(library: &Path) -> PathBuf {
    std::fs::canonicalize(library)
        .or_else(|_| std::path::absolute(library))
        .unwrap_or_else(|_| library.to_path_buf())
}

/// Loads ONNX Runtime from `library`, once per process: a later call returns the same
/// environment for the same library (the same file by another path too) and refuses another
/// one, which the process cannot load beside it.
pub fn load_runtime(library: &Path) -> Result<&'static Environment> {
    let given = resolved(library);
    let same = |(env, loaded): &'static (Environment, PathBuf)| {
        if *loaded == given {
            return Ok(env);
        }
        Err(SlipMpcError::Runtime {
            reason: format!(
                "ONNX Runtime is already loaded from {} in this process, which cannot load \
                 another library ({}); pass that one",
                loaded.display(),
                library.display()
            ),
        })
    };
    if let Some(loaded) = ENVIRONMENT.get() {
        return same(loaded);
    }
    if !library.is_file() {
        return Err(SlipMpcError::Runtime {
            reason: format!(
                "ONNX Runtime library {} does not exist; pass the libonnxruntime.so.* shipped in \
                 the onnxruntime wheel (onnxruntime/capi/), version ≥ 1.23",
                library.display()
            ),
        });
    }
    let builder = ort::init_from(library).map_err(|e| SlipMpcError::Runtime {
        reason: format!(
            "cannot load ONNX Runtime from {}: {e} (slipmpc needs onnxruntime ≥ 1.23)",
            library.display()
        ),
    })?;
    let env = builder
        .with_name("slipmpc")
        .build()
        .map_err(|e| runtime_error("creating the ONNX Runtime environment", &e))?;
    // Two threads may get here at once: the first stored wins, and the other is checked
    // against it like any later call.
    same(ENVIRONMENT.get_or_init(|| (env, given.clone())))
}

fn runtime_error(doing: &str, e: &ort::Error) -> SlipMpcError {
    SlipMpcError::Runtime {
        reason: format!("{doing}: {e}"),
    }
}

fn session_builder(env: &Environment, threads: usize) -> ort::Result<SessionBuilder> {
    Ok(Session::builder(env)?
        .with_optimization_level(GraphOptimizationLevel::All)?
        .with_intra_threads(threads)?
        .with_inter_threads(1)?
        .with_intra_op_spinning(false)?
        .with_inter_op_spinning(false)?)
}

/// One axis of a model input as the controller feeds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Fed a batch of candidates: must be dynamic.
    Batch,
    /// Fed this size: the graph's axis must be it or dynamic.
    Size(usize),
}

impl std::fmt::Display for Axis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Batch => f.write_str("dynamic"),
            Self::Size(n) => write!(f, "{n}"),
        }
    }
}

/// The context inputs `tactile_context` [batch, 10, 48] and `robot_context` [batch, 10, 6],
/// fed `batch` contexts.
fn expect_context_inputs(model: &OnnxModel, batch: Axis) -> Result<()> {
    use Axis::Size;
    model.expect_shape(
        "tactile_context",
        &[batch, Size(CONTEXT), Size(TACTILE_DIM)],
    )?;
    model.expect_shape("robot_context", &[batch, Size(CONTEXT), Size(TWIST_DIM)])
}

/// The `actions` input [batch, horizon, 6] (after the horizon's own, clearer check).
fn expect_actions_input(model: &OnnxModel, batch: Axis, horizon: usize) -> Result<()> {
    model.expect_dim("actions", 1, horizon, "horizon")?;
    model.expect_shape(
        "actions",
        &[batch, Axis::Size(horizon), Axis::Size(TWIST_DIM)],
    )
}

/// The classifier's input `tactile` [batch, frames, 48].
pub(crate) fn expect_classifier_input(model: &OnnxModel, batch: Axis, frames: usize) -> Result<()> {
    model.expect_shape(
        "tactile",
        &[batch, Axis::Size(frames), Axis::Size(TACTILE_DIM)],
    )
}

/// One ONNX session whose input and output names were checked against what we feed it.
#[derive(Debug)]
pub struct OnnxModel {
    session: Session,
    path: PathBuf,
    /// `path` for error messages, formatted once (not on every call).
    name: String,
}

impl OnnxModel {
    /// Opens `path` as a graph of `kind` with `threads` intra-op threads: the file is checked
    /// first ([`ModelFile::verify`]: its stamp, kind, precision, `horizon` when given, finite
    /// weights), then ONNX Runtime loads the very bytes that were checked, and its inputs must
    /// be exactly the kind's (in order, float32) and its outputs include the kind's.
    pub fn load(
        env: &Environment,
        path: &Path,
        kind: GraphKind,
        horizon: Option<usize>,
        threads: usize,
    ) -> Result<Self> {
        let file = ModelFile::read(path)?;
        Self::from_file(env, path, &file, kind, horizon, threads)
    }

    /// [`Self::load`] for a slot that takes any of `kinds`: the file's own `slipmpc_kind`
    /// picks one (then it is checked as that kind); returns the model and its kind.
    pub fn load_one_of(
        env: &Environment,
        path: &Path,
        kinds: &[GraphKind],
        horizon: Option<usize>,
        threads: usize,
    ) -> Result<(Self, GraphKind)> {
        let file = ModelFile::read(path)?;
        let declared = file.get(crate::model_file::KIND_KEY);
        let Some(kind) = kinds.iter().copied().find(|k| Some(k.name()) == declared) else {
            let allowed: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
            let is = match declared {
                Some(kind) => format!(
                    "is a {kind:?} graph (metadata {})",
                    crate::model_file::KIND_KEY
                ),
                None => format!("has no {} metadata", crate::model_file::KIND_KEY),
            };
            let hint = if declared.is_some() {
                "is it under another graph's file name?"
            } else {
                "slipmpc's graphs carry it: export the models with `slipmpc export`"
            };
            return Err(SlipMpcError::Model {
                path: path.display().to_string(),
                reason: format!("{is}, expected one of {allowed:?}; {hint}"),
            });
        };
        Ok((
            Self::from_file(env, path, &file, kind, horizon, threads)?,
            kind,
        ))
    }

    fn from_file(
        env: &Environment,
        path: &Path,
        file: &ModelFile,
        kind: GraphKind,
        horizon: Option<usize>,
        threads: usize,
    ) -> Result<Self> {
        let model_error = |reason: String| SlipMpcError::Model {
            path: path.display().to_string(),
            reason,
        };
        if threads == 0 || threads > 64 {
            return Err(SlipMpcError::parameter(
                "threads",
                "must be in 1..=64",
                threads,
            ));
        }
        file.verify(kind, horizon)?;
        let (inputs, outputs) = (kind.inputs(), kind.outputs());
        // From memory, not the path again: the file could change between check and load.
        let session = session_builder(env, threads)
            .map_err(|e| runtime_error("configuring an ONNX Runtime session", &e))?
            .commit_from_memory(file.bytes())
            .map_err(|e| model_error(format!("ONNX Runtime cannot load it: {e}")))?;
        let got_inputs: Vec<&str> = session
            .inputs()
            .iter()
            .map(ort::value::Outlet::name)
            .collect();
        if got_inputs != inputs {
            return Err(model_error(format!(
                "inputs are {got_inputs:?}, expected {inputs:?}"
            )));
        }
        for input in session.inputs() {
            if let ValueType::Tensor { ty, .. } = input.dtype()
                && *ty != ort::value::TensorElementType::Float32
            {
                return Err(model_error(format!(
                    "input {} is {ty:?}, expected float32",
                    input.name()
                )));
            }
        }
        let got_outputs: Vec<&str> = session
            .outputs()
            .iter()
            .map(ort::value::Outlet::name)
            .collect();
        if let Some(missing) = outputs.iter().find(|o| !got_outputs.contains(o)) {
            return Err(model_error(format!(
                "has no output {missing:?} (outputs are {got_outputs:?})"
            )));
        }
        Ok(Self {
            session,
            path: path.to_path_buf(),
            name: path.display().to_string(),
        })
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the graph has an output `name`.
    pub fn has_output(&self, name: &str) -> bool {
        self.session.outputs().iter().any(|o| o.name() == name)
    }

    /// The static size of output `name`'s dimension `axis` (None if dynamic or absent).
    pub fn output_dim(&self, name: &str, axis: usize) -> Option<usize> {
        self.session
            .outputs()
            .iter()
            .find(|o| o.name() == name)
            .and_then(|o| o.dtype().tensor_shape().and_then(|s| s.get(axis).copied()))
            .and_then(|d| usize::try_from(d).ok())
            .filter(|&d| d > 0)
    }

    /// Fails unless input `name` has static dimension `axis` equal to `expected` (dynamic
    /// dimensions pass).
    pub fn expect_dim(&self, name: &str, axis: usize, expected: usize, what: &str) -> Result<()> {
        let dim = self
            .session
            .inputs()
            .iter()
            .find(|i| i.name() == name)
            .and_then(|i| i.dtype().tensor_shape().and_then(|s| s.get(axis).copied()));
        match dim {
            Some(d) if d > 0 && d as usize != expected => Err(SlipMpcError::parameter(
                what,
                format!(
                    "must equal the model's (input {name} of {} has {d})",
                    self.path.display()
                ),
                expected,
            )),
            _ => Ok(()),
        }
    }

    /// Fails with [`SlipMpcError::Model`] unless input `name` has the rank and the sizes the
    /// controller feeds it, with a dynamic axis where it feeds a batch of candidates (a graph
    /// exported with a fixed batch would load, then fail on the first step that optimises).
    /// Inputs without shape information (no rank: no contract input is a scalar) pass.
    pub fn expect_shape(&self, name: &str, axes: &[Axis]) -> Result<()> {
        let Some(shape) = self
            .session
            .inputs()
            .iter()
            .find(|i| i.name() == name)
            .and_then(|i| i.dtype().tensor_shape().map(|s| s.to_vec()))
            .filter(|s| !s.is_empty())
        else {
            return Ok(());
        };
        let fits = shape.len() == axes.len()
            && shape.iter().zip(axes).all(|(&d, axis)| match axis {
                Axis::Batch => d <= 0,
                Axis::Size(n) => d <= 0 || usize::try_from(d) == Ok(*n),
            });
        if fits {
            return Ok(());
        }
        let expected: Vec<String> = axes.iter().map(ToString::to_string).collect();
        let got: Vec<String> = shape
            .iter()
            .map(|&d| {
                if d > 0 {
                    d.to_string()
                } else {
                    "dynamic".to_owned()
                }
            })
            .collect();
        Err(SlipMpcError::Model {
            path: self.path.display().to_string(),
            reason: format!(
                "input {name} has shape [{}], expected [{}]",
                got.join(", "),
                expected.join(", ")
            ),
        })
    }

    /// Runs the session on float32 inputs `(shape, data)` in input order and copies the
    /// named outputs into `outputs` (each must have exactly the output's size).
    pub fn run(
        &mut self,
        inputs: &[(&[usize], &[f32])],
        outputs: &mut [(&str, &mut [f32])],
    ) -> Result<()> {
        let mut values = Vec::with_capacity(inputs.len());
        for &(shape, data) in inputs {
            let shape: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
            let tensor = TensorRef::from_array_view((shape, data))
                .map_err(|e| runtime_error("wrapping an input tensor", &e))?;
            values.push(ort::session::SessionInputValue::from(tensor));
        }
        let path = &self.name;
        let result = self
            .session
            .run(values.as_slice())
            .map_err(|e| runtime_error(&format!("running {path}"), &e))?;
        for (name, out) in outputs.iter_mut() {
            let value = result.get(*name).ok_or_else(|| SlipMpcError::Model {
                path: path.clone(),
                reason: format!("produced no output {name:?}"),
            })?;
            let (shape, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| runtime_error(&format!("reading output {name}"), &e))?;
            if data.len() != out.len() {
                return Err(SlipMpcError::Model {
                    path: path.clone(),
                    reason: format!(
                        "output {name} has shape {shape:?} ({} values), expected {} values",
                        data.len(),
                        out.len()
                    ),
                });
            }
            out.copy_from_slice(data);
        }
        Ok(())
    }
}

/// Checks that a context has the shape the forward model reads.
pub fn check_context(tactile: &[f32], robot: &[f32]) -> Result<()> {
    if tactile.len() != CONTEXT * TACTILE_DIM {
        return Err(SlipMpcError::shape(
            "tactile_context",
            format_shape(&[CONTEXT, TACTILE_DIM]),
            format!("{} values", tactile.len()),
        ));
    }
    if robot.len() != CONTEXT * TWIST_DIM {
        return Err(SlipMpcError::shape(
            "robot_context",
            format_shape(&[CONTEXT, TWIST_DIM]),
            format!("{} values", robot.len()),
        ));
    }
    crate::error::ensure_tactile("tactile_context", tactile)?;
    crate::error::ensure_twists("robot_context", robot)
}

/// A slip predictor the controller can set a context on and evaluate plans with.
pub trait ContextualSlipModel: SlipEvaluator {
    /// Sets the observed context for the following evaluations: `tactile` `[10][48]` frames
    /// (sensor units) and `robot` `[10][6]` measured twists (m/s, rad/s).
    fn set_context(&mut self, tactile: &[f32], robot: &[f32]) -> Result<()>;
    /// Horizon the model predicts over.
    fn horizon(&self) -> usize;
    /// Slip per step of one plan (the fast path's check of the reference); a model may use a
    /// cheaper route for a single plan than for a batch.
    fn evaluate_one(&mut self, plan: &[f32], slip_prob: &mut [f32]) -> Result<()> {
        self.evaluate(plan, 1, slip_prob)
    }
    /// Sets κ of an ensemble's upper bound `mean + κ·std`; models without an ensemble ignore it.
    fn set_uncertainty(&mut self, kappa: f64) -> Result<()> {
        let _ = kappa;
        Ok(())
    }
}

/// ACTP split at the actions: the context is encoded once per step (`actp_encode.onnx`), then
/// candidates are rolled out and classified together (`actp_rollout_slip.onnx`).
///
/// The encoding is lazy: a step that ends on the fast path checks the reference with the
/// fused graph (`actp_slip.onnx`, one call) when it is attached ([`Self::with_fused`]) and
/// never encodes.
///
/// With an ensemble rollout graph (`actp_rollout_slip_ensemble.onnx`, output `slip_members`
/// `[N, K, c]`) a plan's slip per step is the ensemble's upper bound, the members' mean plus
/// `uncertainty` (κ) times their standard deviation, so that plans the members disagree on
/// are not trusted.
#[derive(Debug)]
pub struct SplitSlipModel {
    encode: OnnxModel,
    rollout: OnnxModel,
    fused: Option<OnnxModel>,
    horizon: usize,
    /// Ensemble members K (0: a single classifier, output `slip_prob`).
    members: usize,
    /// κ of the ensemble's bound.
    uncertainty: f32,
    scratch_members: Vec<f32>,
    /// The encoded state, `STATE_NAMES` order, each `[1, dim]`.
    state: Vec<Vec<f32>>,
    state_dims: Vec<usize>,
    tactile: Vec<f32>,
    robot: Vec<f32>,
    has_context: bool,
    encoded: bool,
    scratch_pred: Vec<f32>,
}

impl SplitSlipModel {
    /// Opens `encode` and `rollout_slip` (paths; the rollout in `precision`: the fp32
    /// `actp_rollout_slip` or the int8 graph) with `threads` intra-op threads each, both
    /// checked for `horizon`.
    pub fn load(
        env: &Environment,
        encode: &Path,
        rollout_slip: &Path,
        precision: Precision,
        horizon: usize,
        threads: usize,
    ) -> Result<Self> {
        let encode = OnnxModel::load(env, encode, GraphKind::ActpEncode, Some(horizon), threads)?;
        // The rollout slot takes the single classifier's graph or the ensemble's, as the file
        // says (both checked as that kind), in the precision asked for.
        let rollout_kinds = match precision {
            Precision::Fp32 => [
                GraphKind::ActpRolloutSlip,
                GraphKind::ActpRolloutSlipEnsemble,
            ],
            Precision::Int8 => [
                GraphKind::ActpRolloutSlipInt8,
                GraphKind::ActpRolloutSlipEnsembleInt8,
            ],
        };
        let (rollout, rollout_kind) =
            OnnxModel::load_one_of(env, rollout_slip, &rollout_kinds, Some(horizon), threads)?;
        let members = if rollout_kind.outputs().contains(&SLIP_MEMBERS) {
            rollout
                .output_dim(SLIP_MEMBERS, 1)
                .ok_or_else(|| SlipMpcError::Model {
                    path: rollout.path().display().to_string(),
                    reason: format!("output {SLIP_MEMBERS} has no static member axis [N, K, c]"),
                })?
        } else {
            0
        };
        // The encoder and the state inputs are fed one context; the actions, the candidates.
        encode.expect_dim("tactile_context", 1, CONTEXT, "context")?;
        expect_context_inputs(&encode, Axis::Size(1))?;
        expect_actions_input(&rollout, Axis::Batch, horizon)?;
        // State sizes: read from the encoder's outputs (hidden size is a model choice).
        let mut state_dims = Vec::with_capacity(STATE_NAMES.len());
        for name in STATE_NAMES {
            let dim = encode
                .session
                .outputs()
                .iter()
                .find(|o| o.name() == name)
                .and_then(|o| o.dtype().tensor_shape().and_then(|s| s.last().copied()))
                .filter(|&d| d > 0)
                .ok_or_else(|| SlipMpcError::Model {
                    path: encode.path().display().to_string(),
                    reason: format!("output {name} has no static last dimension"),
                })?;
            let dim = dim as usize;
            // The rollout must take the encoder's state: graphs of two exports do not fit.
            rollout.expect_shape(name, &[Axis::Size(1), Axis::Size(dim)])?;
            state_dims.push(dim);
        }
        Ok(Self {
            state: state_dims.iter().map(|&d| vec![0.0; d]).collect(),
            state_dims,
            encode,
            rollout,
            fused: None,
            horizon,
            members,
            uncertainty: 1.0,
            scratch_members: Vec::new(),
            tactile: Vec::with_capacity(CONTEXT * TACTILE_DIM),
            robot: Vec::with_capacity(CONTEXT * TWIST_DIM),
            has_context: false,
            encoded: false,
            scratch_pred: Vec::new(),
        })
    }

    /// Ensemble members of the rollout graph (0: a single classifier).
    pub fn members(&self) -> usize {
        self.members
    }

    /// Attaches the fused forward model + classifier (`actp_slip.onnx`) for single-plan checks.
    ///
    /// With an ensemble rollout the reference is checked by the ensemble too, so this is an
    /// error: the fused graph holds the single classifier.
    pub fn with_fused(mut self, env: &Environment, fused: &Path, threads: usize) -> Result<Self> {
        if self.members > 0 {
            return Err(SlipMpcError::parameter(
                "fused",
                "must be None with an ensemble rollout graph (the reference is checked by the \
                 ensemble)",
                fused.display(),
            ));
        }
        let model = OnnxModel::load(env, fused, GraphKind::ActpSlip, Some(self.horizon), threads)?;
        // It checks one plan (the reference) at a time.
        expect_context_inputs(&model, Axis::Size(1))?;
        expect_actions_input(&model, Axis::Size(1), self.horizon)?;
        self.fused = Some(model);
        Ok(self)
    }

    fn ensure_encoded(&mut self) -> Result<()> {
        if !self.has_context {
            return Err(no_context());
        }
        if self.encoded {
            return Ok(());
        }
        let ts = [1, CONTEXT, TACTILE_DIM];
        let rs = [1, CONTEXT, TWIST_DIM];
        let (a, rest) = self.state.split_at_mut(1);
        let (b, rest) = rest.split_at_mut(1);
        let (c, rest) = rest.split_at_mut(1);
        let (d, rest) = rest.split_at_mut(1);
        let (e, f) = rest.split_at_mut(1);
        let mut outputs = [
            (STATE_NAMES[0], a[0].as_mut_slice()),
            (STATE_NAMES[1], b[0].as_mut_slice()),
            (STATE_NAMES[2], c[0].as_mut_slice()),
            (STATE_NAMES[3], d[0].as_mut_slice()),
            (STATE_NAMES[4], e[0].as_mut_slice()),
            (STATE_NAMES[5], f[0].as_mut_slice()),
        ];
        self.encode
            .run(&[(&ts, &self.tactile), (&rs, &self.robot)], &mut outputs)?;
        self.encoded = true;
        Ok(())
    }
}

impl ContextualSlipModel for SplitSlipModel {
    fn set_uncertainty(&mut self, kappa: f64) -> Result<()> {
        self.uncertainty = kappa as f32; // range checked with the optimiser's config
        Ok(())
    }

    fn set_context(&mut self, tactile: &[f32], robot: &[f32]) -> Result<()> {
        check_context(tactile, robot)?;
        self.tactile.clear();
        self.tactile.extend_from_slice(tactile);
        self.robot.clear();
        self.robot.extend_from_slice(robot);
        self.has_context = true;
        self.encoded = false;
        Ok(())
    }

    fn horizon(&self) -> usize {
        self.horizon
    }

    fn evaluate_one(&mut self, plan: &[f32], slip_prob: &mut [f32]) -> Result<()> {
        let c = self.horizon;
        check_batch(plan, 1, c, slip_prob)?;
        let Some(fused) = self.fused.as_mut() else {
            return self.evaluate(plan, 1, slip_prob);
        };
        if !self.has_context {
            return Err(no_context());
        }
        self.scratch_pred.resize(c * TACTILE_DIM, 0.0);
        fused.run(
            &[
                (&[1, CONTEXT, TACTILE_DIM], &self.tactile),
                (&[1, CONTEXT, TWIST_DIM], &self.robot),
                (&[1, c, TWIST_DIM], plan),
            ],
            &mut [
                ("slip_prob", slip_prob),
                ("tactile_pred", self.scratch_pred.as_mut_slice()),
            ],
        )
    }
}

impl SlipEvaluator for SplitSlipModel {
    fn evaluate(&mut self, plans: &[f32], count: usize, slip_prob: &mut [f32]) -> Result<()> {
        self.ensure_encoded()?;
        let c = self.horizon;
        check_batch(plans, count, c, slip_prob)?;
        let shapes: Vec<[usize; 2]> = self.state_dims.iter().map(|&d| [1, d]).collect();
        let action_shape = [count, c, TWIST_DIM];
        let mut inputs: Vec<(&[usize], &[f32])> = shapes
            .iter()
            .zip(&self.state)
            .map(|(s, v)| (s.as_slice(), v.as_slice()))
            .collect();
        inputs.push((&action_shape, plans));
        self.scratch_pred.resize(count * c * TACTILE_DIM, 0.0);
        if self.members == 0 {
            return self.rollout.run(
                &inputs,
                &mut [
                    ("slip_prob", slip_prob),
                    ("tactile_pred", self.scratch_pred.as_mut_slice()),
                ],
            );
        }
        let k = self.members;
        self.scratch_members.resize(count * k * c, 0.0);
        self.rollout.run(
            &inputs,
            &mut [
                (SLIP_MEMBERS, self.scratch_members.as_mut_slice()),
                ("tactile_pred", self.scratch_pred.as_mut_slice()),
            ],
        )?;
        crate::optimiser::ensure_probabilities(&self.scratch_members)?;
        ensemble_bound(
            &self.scratch_members,
            count,
            k,
            c,
            self.uncertainty,
            slip_prob,
        );
        Ok(())
    }
}

/// Per plan and step, `mean + κ·std` of the `k` members' probabilities (population standard
/// deviation), clamped to [0, 1]: `members` is `[count][k][c]`, `out` `[count][c]`.
pub fn ensemble_bound(
    members: &[f32],
    count: usize,
    k: usize,
    c: usize,
    kappa: f32,
    out: &mut [f32],
) {
    let kf = k as f32;
    for (plan, row) in members
        .chunks_exact(k * c)
        .zip(out.chunks_exact_mut(c))
        .take(count)
    {
        for (j, o) in row.iter_mut().enumerate() {
            let mut sum = 0.0_f32;
            let mut sq = 0.0_f32;
            for m in 0..k {
                let p = plan[m * c + j];
                sum += p;
                sq += p * p;
            }
            let mean = sum / kf;
            let var = (sq / kf - mean * mean).max(0.0);
            *o = (mean + kappa * var.sqrt()).clamp(0.0, 1.0);
        }
    }
}

/// The docs/DESIGN.md §4 contract models: `actp.onnx` on the tiled context, then
/// `slip_classifier.onnx` on the predicted frames.
#[derive(Debug)]
pub struct ContractSlipModel {
    actp: OnnxModel,
    classifier: OnnxModel,
    horizon: usize,
    tactile: Vec<f32>,
    robot: Vec<f32>,
    tiled_tactile: Vec<f32>,
    tiled_robot: Vec<f32>,
    pred: Vec<f32>,
    has_context: bool,
}

impl ContractSlipModel {
    /// Opens `actp` and `slip_classifier` with `threads` intra-op threads each.
    pub fn load(
        env: &Environment,
        actp: &Path,
        classifier: &Path,
        horizon: usize,
        threads: usize,
    ) -> Result<Self> {
        let actp = OnnxModel::load(env, actp, GraphKind::Actp, Some(horizon), threads)?;
        actp.expect_dim("tactile_context", 1, CONTEXT, "context")?;
        // The context is tiled to one per candidate; the classifier reads their predictions.
        expect_context_inputs(&actp, Axis::Batch)?;
        expect_actions_input(&actp, Axis::Batch, horizon)?;
        let classifier = OnnxModel::load(
            env,
            classifier,
            GraphKind::SlipClassifier,
            Some(horizon),
            threads,
        )?;
        expect_classifier_input(&classifier, Axis::Batch, horizon)?;
        Ok(Self {
            actp,
            classifier,
            horizon,
            tactile: Vec::new(),
            robot: Vec::new(),
            tiled_tactile: Vec::new(),
            tiled_robot: Vec::new(),
            pred: Vec::new(),
            has_context: false,
        })
    }

    /// Predicted frames `[count][horizon][48]` of the last evaluation.
    pub fn last_prediction(&self) -> &[f32] {
        &self.pred
    }
}

impl ContextualSlipModel for ContractSlipModel {
    fn set_context(&mut self, tactile: &[f32], robot: &[f32]) -> Result<()> {
        check_context(tactile, robot)?;
        self.tactile.clear();
        self.tactile.extend_from_slice(tactile);
        self.robot.clear();
        self.robot.extend_from_slice(robot);
        self.has_context = true;
        Ok(())
    }

    fn horizon(&self) -> usize {
        self.horizon
    }
}

impl SlipEvaluator for ContractSlipModel {
    fn evaluate(&mut self, plans: &[f32], count: usize, slip_prob: &mut [f32]) -> Result<()> {
        if !self.has_context {
            return Err(no_context());
        }
        let c = self.horizon;
        check_batch(plans, count, c, slip_prob)?;
        // The contract graph has no broadcast: tile the context over the batch (buffers grow
        // to the largest batch once and are reused).
        tile(&self.tactile, count, &mut self.tiled_tactile);
        tile(&self.robot, count, &mut self.tiled_robot);
        self.pred.resize(count * c * TACTILE_DIM, 0.0);
        self.actp.run(
            &[
                (&[count, CONTEXT, TACTILE_DIM], &self.tiled_tactile),
                (&[count, CONTEXT, TWIST_DIM], &self.tiled_robot),
                (&[count, c, TWIST_DIM], plans),
            ],
            &mut [("tactile_pred", self.pred.as_mut_slice())],
        )?;
        self.classifier.run(
            &[(&[count, c, TACTILE_DIM], &self.pred)],
            &mut [("slip_prob", slip_prob)],
        )
    }
}

fn no_context() -> SlipMpcError {
    SlipMpcError::parameter(
        "context",
        "must be set (set_context) before evaluating plans",
        "none",
    )
}

fn tile(src: &[f32], count: usize, dst: &mut Vec<f32>) {
    dst.clear();
    for _ in 0..count {
        dst.extend_from_slice(src);
    }
}

pub(crate) fn check_batch(plans: &[f32], count: usize, horizon: usize, slip: &[f32]) -> Result<()> {
    if plans.len() != count * horizon * TWIST_DIM || slip.len() != count * horizon || count == 0 {
        return Err(SlipMpcError::shape(
            "plans",
            format!("[{count}, {horizon}, 6] with slip_prob [{count}, {horizon}], count ≥ 1"),
            format!("{} plan values, {} slip values", plans.len(), slip.len()),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod ensemble_tests {
    use super::ensemble_bound;

    #[test]
    fn bound_is_mean_plus_kappa_std_and_monotone_in_kappa() {
        // one plan, K = 4 members, c = 2 steps
        let members = [0.1, 0.5, 0.3, 0.9, 0.3, 0.5, 0.3, 0.5];
        let mut out = [0.0_f32; 2];
        ensemble_bound(&members, 1, 4, 2, 0.0, &mut out);
        assert!(
            (out[0] - 0.25).abs() < 1e-6 && (out[1] - 0.6).abs() < 1e-6,
            "{out:?}"
        );
        ensemble_bound(&members, 1, 4, 2, 1.0, &mut out);
        let std0 = (0.0075_f32).sqrt(); // members 0.1, 0.3, 0.3, 0.3 at step 0
        assert!((out[0] - (0.25 + std0)).abs() < 1e-5, "{out:?}");
        let mut last = [0.0_f32; 2];
        for kappa in [0.0, 0.5, 1.0, 2.0, 4.0] {
            ensemble_bound(&members, 1, 4, 2, kappa, &mut out);
            assert!(
                out.iter().zip(&last).all(|(a, b)| a >= b),
                "κ {kappa}: {out:?}"
            );
            assert!(out.iter().all(|&p| (0.0..=1.0).contains(&p)));
            last = out;
        }
    }
}
