//! Python bindings (`slipmpc._core`). The only file with pyo3 in it: it converts arrays,
//! releases the GIL around the work, and maps [`SlipMpcError`] to Python exceptions in one
//! place ([`exception_for`]).
//!
//! Arrays: float32 and float64 ndarrays are computed in their own precision (float64 when the
//! inputs of one call mix the two); integer ndarrays are read as float64 (whatever their width)
//! and byte-swapped float32/float64 ones as their type; nested sequences of numbers are read as
//! float64; any other dtype (bool, float16, complex, …) is a `DTypeError`.

use numpy::{
    PyArray1, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyException, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyBytes, PyDict, PyInt, PyTuple, PyType};

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard, TryLockError};

use crate::basis::{DEFAULT_HORIZON, DEFAULT_N_BASIS, DEFAULT_WIDTH, MAX_HORIZON, MAX_N_BASIS};
use crate::contract::{
    CONTEXT, GraphKind, HORIZON, MAX_ANGULAR_TWIST, MAX_LINEAR_TWIST, MAX_TACTILE, Precision,
    STATE_NAMES, TACTILE_DIM,
};
use crate::controller::{StepResult, TrajectoryController};
use crate::error::format_shape;
use crate::inference::{ContractSlipModel, SplitSlipModel, load_runtime};
use crate::model_file::{self, ModelFile};
use crate::optimiser::{MAX_ITERATIONS, MAX_SAMPLES, OptimiserConfig};
use crate::reactive::ReactiveAccelerationRule;
use crate::{AccelerationBounds, GaussianBasis, Real, SlipMpcError, TWIST_DIM, spherical};

// ---------------------------------------------------------------------------------------------
// Exceptions

/// The exception classes, made once per interpreter. Input faults derive from both
/// `SlipMpcError` and `ValueError`, which `create_exception!` (one base only) cannot express.
struct Exceptions {
    base: Py<PyType>,
    input: Py<PyType>,
    shape: Py<PyType>,
    dtype: Py<PyType>,
    non_finite: Py<PyType>,
    parameter: Py<PyType>,
    model_file: Py<PyType>,
    runtime: Py<PyType>,
    in_use: Py<PyType>,
}

static EXCEPTIONS: PyOnceLock<Exceptions> = PyOnceLock::new();

fn exceptions(py: Python<'_>) -> PyResult<&Exceptions> {
    EXCEPTIONS.get_or_try_init(py, || {
        let make = |name: &str, bases: Bound<'_, PyTuple>, doc: &str| -> PyResult<Py<PyType>> {
            let namespace = PyDict::new(py);
            namespace.set_item("__module__", "slipmpc")?;
            namespace.set_item("__doc__", doc)?;
            let class = py
                .get_type::<PyType>()
                .call1((name, bases, namespace))?
                .cast_into::<PyType>()?;
            Ok(class.unbind())
        };
        let base = make(
            "SlipMpcError",
            PyTuple::new(py, [py.get_type::<PyException>()])?,
            "Base class of every error slipmpc raises.",
        )?;
        let input = make(
            "InputError",
            PyTuple::new(py, [base.bind(py).clone(), py.get_type::<PyValueError>()])?,
            "An argument was wrong: its shape, dtype, values or a parameter's range.",
        )?;
        let sub =
            |name: &str, doc: &str| make(name, PyTuple::new(py, [input.bind(py).clone()])?, doc);
        let runtime = make(
            "OnnxRuntimeError",
            PyTuple::new(py, [base.bind(py).clone(), py.get_type::<PyRuntimeError>()])?,
            "ONNX Runtime could not be loaded (missing or too old library) or failed to run.",
        )?;
        let in_use = make(
            "ConcurrentUseError",
            PyTuple::new(py, [base.bind(py).clone(), py.get_type::<PyRuntimeError>()])?,
            "A controller was called from a second thread while a first was in it: a \
             controller is not shared between threads, each thread needs its own.",
        )?;
        Ok(Exceptions {
            in_use,
            model_file: sub(
                "ModelFileError",
                "A model file is missing, malformed or does not honour the I/O contract.",
            )?,
            runtime,
            shape: sub("ShapeError", "An array had the wrong shape.")?,
            dtype: sub(
                "DTypeError",
                "An array held something other than numbers (float32, float64 or integers).",
            )?,
            non_finite: sub("NonFiniteError", "An input held NaN or infinity.")?,
            parameter: sub(
                "ParameterError",
                "A parameter was outside its allowed range.",
            )?,
            base,
            input,
        })
    })
}

/// The one place where core errors become Python exceptions.
fn exception_for(py: Python<'_>, error: &SlipMpcError) -> PyErr {
    let classes = match exceptions(py) {
        Ok(classes) => classes,
        Err(e) => return e,
    };
    let class = match error {
        SlipMpcError::Shape { .. } => &classes.shape,
        SlipMpcError::NonFinite { .. } => &classes.non_finite,
        SlipMpcError::DType { .. } => &classes.dtype,
        SlipMpcError::InvalidParameter { .. } => &classes.parameter,
        SlipMpcError::Model { .. } => &classes.model_file,
        SlipMpcError::Runtime { .. } => &classes.runtime,
        SlipMpcError::InUse { .. } => &classes.in_use,
    };
    PyErr::from_type(class.bind(py).clone(), error.to_string())
}

impl From<SlipMpcError> for PyErr {
    fn from(error: SlipMpcError) -> Self {
        Python::attach(|py| exception_for(py, &error))
    }
}

// ---------------------------------------------------------------------------------------------
// Array conversion

/// An input array copied out of Python (so the work can run without the GIL).
struct FloatInput {
    /// The argument's name, for error messages.
    what: String,
    shape: Vec<usize>,
    data: FloatData,
    /// Came from a Python scalar or sequence rather than an ndarray: like numpy's weak
    /// scalars, it does not promote a float32 computation to float64.
    weak: bool,
}

enum FloatData {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// An integer array as float64 (whatever its width: a float32 computation with it is done in
/// float64), a float32 or float64 array in the other byte order as the same type in this one;
/// any other array as it is (refused next).
fn converted_array<'py>(
    array: &Bound<'py, PyUntypedArray>,
) -> PyResult<Bound<'py, PyUntypedArray>> {
    let dtype = array.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    let itemsize: usize = dtype.getattr("itemsize")?.extract()?;
    let target = match kind.as_str() {
        "i" | "u" => array.py().import("numpy")?.getattr("float64")?,
        "f" if matches!(itemsize, 4 | 8) => dtype.call_method1("newbyteorder", ("=",))?,
        _ => return Ok(array.clone()),
    };
    Ok(array
        .call_method1("astype", (target,))?
        .cast_into::<PyUntypedArray>()?)
}

impl FloatInput {
    fn extract(what: &str, obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        let py = obj.py();
        let weak = obj.cast::<PyUntypedArray>().is_err();
        let array = if let Ok(array) = obj.cast::<PyUntypedArray>() {
            let dtype = array.dtype();
            if dtype.is_equiv_to(&numpy::dtype::<f64>(py))
                || dtype.is_equiv_to(&numpy::dtype::<f32>(py))
            {
                array.clone()
            } else {
                converted_array(array)?
            }
        } else {
            // Sequences and scalars are read as float64 if they hold numbers: numpy alone
            // would also parse strings ("0.1") and take booleans as 0 and 1.
            let numpy = py.import("numpy")?;
            let not_numbers = |scalar: bool| SlipMpcError::DType {
                what: what.to_owned(),
                got: if scalar {
                    format!("a {}", type_name(obj))
                } else {
                    format!("a {} that does not hold only numbers", type_name(obj))
                },
            };
            let raw = numpy
                .call_method1("asarray", (obj,))
                .map_err(|_| not_numbers(false))?;
            let kind: String = raw.getattr("dtype")?.getattr("kind")?.extract()?;
            if !matches!(kind.as_str(), "f" | "i" | "u") {
                let ndim: usize = raw.getattr("ndim")?.extract()?;
                return Err(not_numbers(ndim == 0).into());
            }
            raw.call_method1("astype", (numpy.getattr("float64")?,))?
                .cast_into::<PyUntypedArray>()?
        };
        // numpy.ma keeps the hidden values in the data: computing on them would use what the
        // caller marked as missing. Only subclasses can carry a mask; a plain ndarray pays one
        // type comparison.
        if !weak && !obj.get_type().is(py.get_type::<PyUntypedArray>()) && obj.hasattr("mask")? {
            let masked: usize = py
                .import("numpy")?
                .getattr("ma")?
                .call_method1("count_masked", (obj,))?
                .extract()?;
            if masked > 0 {
                return Err(SlipMpcError::DType {
                    what: what.to_owned(),
                    got: format!(
                        "a masked array with {masked} masked entries (fill them first, e.g. \
                         numpy.ma.filled(x, value))"
                    ),
                }
                .into());
            }
        }
        let shape = array.shape().to_vec();
        let dtype = array.dtype();
        let data = if dtype.is_equiv_to(&numpy::dtype::<f64>(py)) {
            FloatData::F64(owned::<f64>(&array.cast::<PyArrayDyn<f64>>()?.readonly()))
        } else if dtype.is_equiv_to(&numpy::dtype::<f32>(py)) {
            FloatData::F32(owned::<f32>(&array.cast::<PyArrayDyn<f32>>()?.readonly()))
        } else {
            return Err(SlipMpcError::DType {
                what: what.to_owned(),
                got: dtype.str()?.to_string(),
            }
            .into());
        };
        let input = Self {
            what: what.to_owned(),
            shape,
            data,
            weak,
        };
        input.ensure_finite(what)?;
        Ok(input)
    }

    fn ensure_finite(&self, what: &str) -> Result<(), SlipMpcError> {
        match &self.data {
            FloatData::F32(v) => crate::error::ensure_finite(what, v),
            FloatData::F64(v) => crate::error::ensure_finite(what, v),
        }
    }

    fn is_f32(&self) -> bool {
        matches!(self.data, FloatData::F32(_))
    }

    fn allows_f32(&self) -> bool {
        self.weak || self.is_f32()
    }

    fn into_f64(self) -> Vec<f64> {
        match self.data {
            FloatData::F64(v) => v,
            FloatData::F32(v) => v.into_iter().map(f64::from).collect(),
        }
    }

    /// Values as f32 (a computation in float32, or the ONNX models' inputs). float64 values
    /// beyond float32's range would turn into ±inf, so they are an error.
    fn into_f32(self) -> Result<Vec<f32>, SlipMpcError> {
        match self.data {
            FloatData::F32(v) => Ok(v),
            FloatData::F64(v) => {
                let out: Vec<f32> = v.iter().map(|&x| x as f32).collect();
                match out.iter().position(|x| !x.is_finite()) {
                    None => Ok(out),
                    Some(index) => Err(SlipMpcError::parameter(
                        &self.what,
                        "values must lie within float32's range (±3.4e38) when computed in \
                         float32",
                        format!("{:e} at flat index {index}", v[index]),
                    )),
                }
            }
        }
    }

    fn shape_text(&self) -> String {
        format_shape(&self.shape)
    }
}

/// The values in logical (row-major) order, whatever the array's memory layout.
fn owned<T: numpy::Element + Copy>(array: &PyReadonlyArrayDyn<'_, T>) -> Vec<T> {
    // `as_slice` also accepts Fortran-contiguous arrays (transposes among them) and returns
    // them in memory order, so only C order may be copied as is.
    if array.is_c_contiguous()
        && let Ok(slice) = array.as_slice()
    {
        return slice.to_vec();
    }
    array.as_array().iter().copied().collect()
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "object".to_owned(), |n| n.to_string())
}

fn to_numpy<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data)
        .reshape(shape.to_vec())?
        .into_any())
}

/// Runs `f` in the precision the inputs call for, without the GIL, and returns an ndarray.
fn dispatch<'py>(
    py: Python<'py>,
    inputs: Vec<FloatInput>,
    shape: &[usize],
    f32_fn: impl FnOnce(Vec<Vec<f32>>) -> Result<Vec<f32>, SlipMpcError> + Send,
    f64_fn: impl FnOnce(Vec<Vec<f64>>) -> Result<Vec<f64>, SlipMpcError> + Send,
) -> PyResult<Bound<'py, PyAny>> {
    // float32 when every ndarray is float32 (scalars and lists follow); float64 otherwise.
    let any_f32 = inputs.iter().any(FloatInput::is_f32);
    if any_f32 && inputs.iter().all(FloatInput::allows_f32) {
        let values = inputs
            .into_iter()
            .map(FloatInput::into_f32)
            .collect::<Result<Vec<_>, _>>()?;
        let out = py.detach(move || f32_fn(values))?;
        to_numpy(py, out, shape)
    } else {
        let values: Vec<Vec<f64>> = inputs.into_iter().map(FloatInput::into_f64).collect();
        let out = py.detach(move || f64_fn(values))?;
        to_numpy(py, out, shape)
    }
}

fn ensure_last_axis_6(what: &str, input: &FloatInput) -> Result<(), SlipMpcError> {
    if input.shape.last() == Some(&TWIST_DIM) {
        Ok(())
    } else {
        Err(SlipMpcError::shape(what, "[..., 6]", input.shape_text()))
    }
}

// ---------------------------------------------------------------------------------------------
// Spherical maps

fn map_twists<T: Real>(
    values: &[T],
    f: fn(&[T], &mut [T]) -> crate::Result<()>,
) -> crate::Result<Vec<T>> {
    let mut out = vec![T::ZERO; values.len()];
    f(values, &mut out)?;
    Ok(out)
}

/// Twists `[..., 6]` (V_x, V_y, V_z, W_x, W_y, W_z) → spherical `[..., 6]`
/// (ρ_v, θ_v, φ_v, ρ_w, θ_w, φ_w).
#[pyfunction]
fn twist_to_spherical<'py>(py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let input = FloatInput::extract("x", x)?;
    ensure_last_axis_6("x", &input)?;
    let shape = input.shape.clone();
    dispatch(
        py,
        vec![input],
        &shape,
        |v| map_twists(&v[0], spherical::twists_to_spherical),
        |v| map_twists(&v[0], spherical::twists_to_spherical),
    )
}

/// Spherical `[..., 6]` (ρ_v, θ_v, φ_v, ρ_w, θ_w, φ_w) → twists `[..., 6]`.
#[pyfunction]
fn spherical_to_twist<'py>(py: Python<'py>, s: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let input = FloatInput::extract("s", s)?;
    ensure_last_axis_6("s", &input)?;
    let shape = input.shape.clone();
    dispatch(
        py,
        vec![input],
        &shape,
        |v| map_twists(&v[0], spherical::spherical_to_twists),
        |v| map_twists(&v[0], spherical::spherical_to_twists),
    )
}

// ---------------------------------------------------------------------------------------------
// Basis and modulation

/// Column-normalised Gaussian basis Φ [n_basis, horizon] on normalised time.
#[pyclass(name = "GaussianBasis", module = "slipmpc", frozen)]
struct PyGaussianBasis {
    inner: GaussianBasis,
}

#[pymethods]
impl PyGaussianBasis {
    /// Read like OptimiserConfig's settings: integers (not bools, not floats) in range, a
    /// number (not a bool) for the width; `2**63` is a ParameterError naming the range, not
    /// an OverflowError. None stands for the default.
    #[new]
    #[pyo3(
        signature = (n_basis = None, horizon = None, width = None),
        text_signature = "(n_basis=3, horizon=10, width=0.015)"
    )]
    fn new(
        n_basis: Option<&Bound<'_, PyAny>>,
        horizon: Option<&Bound<'_, PyAny>>,
        width: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let n_basis = n_basis
            .map(|v| count_in("n_basis", v, MAX_N_BASIS))
            .transpose()?
            .unwrap_or(DEFAULT_N_BASIS);
        let horizon = horizon
            .map(|v| count_in("horizon", v, MAX_HORIZON))
            .transpose()?
            .unwrap_or(DEFAULT_HORIZON);
        let width = width
            .map(|v| number("width", v))
            .transpose()?
            .unwrap_or(DEFAULT_WIDTH);
        Ok(Self {
            inner: GaussianBasis::new(n_basis, horizon, width)?,
        })
    }

    /// Number of basis functions n.
    #[getter]
    fn n_basis(&self) -> usize {
        self.inner.n_basis()
    }

    /// Horizon c in control steps.
    #[getter]
    fn horizon(&self) -> usize {
        self.inner.horizon()
    }

    /// Variance h of each Gaussian on normalised time.
    #[getter]
    fn width(&self) -> f64 {
        self.inner.width()
    }

    /// Φ as a new float64 ndarray [n_basis, horizon]; each column sums to 1.
    #[getter]
    fn matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m = self.inner.matrix();
        // nalgebra stores column-major; numpy wants row-major [n, c].
        let rows: Vec<f64> = (0..m.nrows())
            .flat_map(|k| m.row(k).iter().copied().collect::<Vec<_>>())
            .collect();
        to_numpy(py, rows, &[m.nrows(), m.ncols()])
    }

    fn __getnewargs__(&self) -> (usize, usize, f64) {
        (
            self.inner.n_basis(),
            self.inner.horizon(),
            self.inner.width(),
        )
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<Self>()
            .is_ok_and(|o| o.get().inner == self.inner)
    }

    fn __hash__(&self) -> u64 {
        let (n, c, w) = self.__getnewargs__();
        (n as u64).wrapping_mul(1_000_003) ^ (c as u64).wrapping_mul(7919) ^ w.to_bits()
    }

    fn __repr__(&self) -> String {
        format!(
            "GaussianBasis(n_basis={}, horizon={}, width={})",
            self.inner.n_basis(),
            self.inner.horizon(),
            self.inner.width()
        )
    }
}

fn modulate_values<T: Real>(
    basis: &GaussianBasis,
    reference: &[T],
    weights: &[T],
) -> crate::Result<Vec<T>> {
    // The checked entry point: a plan that overflows is an error, not NaN.
    crate::modulate(reference, weights, basis)
}

/// Executed twists for reference [horizon, 6] and weights [n_basis, 6] or [N, n_basis, 6]
/// → [horizon, 6] or [N, horizon, 6].
#[pyfunction]
fn modulate<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    weights: &Bound<'py, PyAny>,
    basis: &Bound<'py, PyGaussianBasis>,
) -> PyResult<Bound<'py, PyAny>> {
    let basis = basis.get().inner.clone();
    let (n, c) = (basis.n_basis(), basis.horizon());
    let reference = FloatInput::extract("reference", reference)?;
    if reference.shape != [c, TWIST_DIM] {
        return Err(SlipMpcError::shape(
            "reference",
            format!(
                "{} (horizon of the basis × 6)",
                format_shape(&[c, TWIST_DIM])
            ),
            reference.shape_text(),
        )
        .into());
    }
    let weights = FloatInput::extract("weights", weights)?;
    let out_shape = match weights.shape.as_slice() {
        [k, 6] if *k == n => vec![c, TWIST_DIM],
        [count, k, 6] if *k == n => vec![*count, c, TWIST_DIM],
        _ => {
            return Err(SlipMpcError::shape(
                "weights",
                format!("[{n}, 6] or [N, {n}, 6] (n_basis of the basis × 6)"),
                weights.shape_text(),
            )
            .into());
        }
    };
    let (basis32, basis64) = (basis.clone(), basis);
    dispatch(
        py,
        vec![reference, weights],
        &out_shape,
        move |v| modulate_values(&basis32, &v[0], &v[1]),
        move |v| modulate_values(&basis64, &v[0], &v[1]),
    )
}

// ---------------------------------------------------------------------------------------------
// Projection

fn bound_values(what: &str, input: FloatInput) -> Result<FloatInput, SlipMpcError> {
    match input.shape.as_slice() {
        [] => {
            let data = match input.data {
                FloatData::F32(v) => FloatData::F32(vec![v[0]; TWIST_DIM]),
                FloatData::F64(v) => FloatData::F64(vec![v[0]; TWIST_DIM]),
            };
            Ok(FloatInput {
                what: input.what,
                shape: vec![TWIST_DIM],
                data,
                weak: input.weak,
            })
        }
        [6] => Ok(input),
        _ => Err(SlipMpcError::shape(
            what,
            "a scalar or [6]",
            input.shape_text(),
        )),
    }
}

fn project_values<T: Real>(values: Vec<Vec<T>>, horizon: usize) -> crate::Result<Vec<T>> {
    let mut it = values.into_iter();
    let (Some(mut trajectory), Some(observed), Some(lb), Some(ub)) =
        (it.next(), it.next(), it.next(), it.next())
    else {
        return Err(SlipMpcError::parameter("inputs", "four arrays", "fewer"));
    };
    let six = |v: &[T]| {
        let mut a = [T::ZERO; 6];
        a.copy_from_slice(&v[..TWIST_DIM]);
        a
    };
    let bounds = AccelerationBounds::new(six(&lb), six(&ub))?;
    bounds.project_batch_in_place(&mut trajectory, horizon, &six(&observed))?;
    Ok(trajectory)
}

/// Projects a trajectory [horizon, 6] (or a batch [N, horizon, 6]) onto the per-step bounds
/// lb < ΔẊ < ub, the first step measured from the observed twist [6].
#[pyfunction]
fn project_acceleration<'py>(
    py: Python<'py>,
    trajectory: &Bound<'py, PyAny>,
    observed: &Bound<'py, PyAny>,
    lb: &Bound<'py, PyAny>,
    ub: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    let trajectory = FloatInput::extract("trajectory", trajectory)?;
    let horizon = match trajectory.shape.as_slice() {
        [c, 6] | [_, c, 6] if *c >= 1 => *c,
        _ => {
            return Err(SlipMpcError::shape(
                "trajectory",
                "[horizon, 6] or [N, horizon, 6] with horizon ≥ 1",
                trajectory.shape_text(),
            )
            .into());
        }
    };
    let observed = FloatInput::extract("observed", observed)?;
    if observed.shape != [TWIST_DIM] {
        return Err(SlipMpcError::shape("observed", "[6]", observed.shape_text()).into());
    }
    let lb = bound_values("lb", FloatInput::extract("lb", lb)?)?;
    let ub = bound_values("ub", FloatInput::extract("ub", ub)?)?;
    let shape = trajectory.shape.clone();
    dispatch(
        py,
        vec![trajectory, observed, lb, ub],
        &shape,
        move |v| project_values(v, horizon),
        move |v| project_values(v, horizon),
    )
}

// ---------------------------------------------------------------------------------------------
// Controller

/// A config number: an int or float, not a bool (which Python would take as 0 or 1).
fn number(name: &str, value: &Bound<'_, PyAny>) -> PyResult<f64> {
    match value.extract::<f64>() {
        Ok(v) if !is_bool(value) => Ok(v),
        // An int beyond float64's range does not convert: it is a number, too large.
        Err(_) if value.is_instance_of::<PyInt>() => Err(SlipMpcError::parameter(
            name,
            "must be a number within float64's range (±1.8e308)",
            repr(value),
        )
        .into()),
        _ => Err(SlipMpcError::parameter(name, "must be a number", repr(value)).into()),
    }
}

/// A number, or None for "the calibrated value in the models' metadata".
fn optional_number(name: &str, value: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
    if value.is_none() {
        Ok(None)
    } else {
        number(name, value).map(Some)
    }
}

/// Python's and numpy's booleans, which extract as the numbers 0 and 1.
fn is_bool(value: &Bound<'_, PyAny>) -> bool {
    value.is_instance_of::<PyBool>() || matches!(type_name(value).as_str(), "bool" | "bool_")
}

/// A config integer (not a bool); its range is checked by the caller.
fn integer<T: for<'a, 'py> FromPyObject<'a, 'py>>(
    name: &str,
    value: &Bound<'_, PyAny>,
    allowed: &str,
) -> PyResult<T> {
    match value.extract::<T>() {
        Ok(v) if !is_bool(value) => Ok(v),
        _ => Err(SlipMpcError::parameter(name, allowed, repr(value)).into()),
    }
}

/// A config count in `1..=max`; the message names the range whatever is wrong with it.
fn count_in(name: &str, value: &Bound<'_, PyAny>, max: usize) -> PyResult<usize> {
    let allowed = format!("must be an integer in [1, {max}]");
    let n: i64 = integer(name, value, &allowed)?;
    usize::try_from(n)
        .ok()
        .filter(|v| (1..=max).contains(v))
        .ok_or_else(|| SlipMpcError::parameter(name, allowed, n).into())
}

fn flag(name: &str, value: &Bound<'_, PyAny>) -> PyResult<bool> {
    value
        .extract::<bool>()
        .map_err(|_| SlipMpcError::parameter(name, "must be True or False", repr(value)).into())
}

fn seed(name: &str, value: &Bound<'_, PyAny>) -> PyResult<u64> {
    integer(name, value, "must be an integer in [0, 2⁶⁴)")
}

/// `repr(value)` for a message, cut to its first 60 characters when longer (a 400-digit int).
fn repr(value: &Bound<'_, PyAny>) -> String {
    let text = value
        .repr()
        .map_or_else(|_| type_name(value), |r| r.to_string());
    let chars = text.chars().count();
    if chars <= 80 {
        return text;
    }
    let head: String = text.chars().take(60).collect();
    format!("{head}… ({chars} characters)")
}

fn six(name: &str, value: &Bound<'_, PyAny>) -> PyResult<[f64; 6]> {
    if is_bool(value) {
        let allowed = "must be a number or 6 numbers";
        return Err(SlipMpcError::parameter(name, allowed, repr(value)).into());
    }
    if let Ok(v) = value.extract::<f64>() {
        // As a list is: `lower=-inf` turned the bound off where `[-inf] * 6` was refused.
        crate::error::ensure_finite(name, &[v])?;
        return Ok([v; 6]);
    }
    let input = FloatInput::extract(name, value)?;
    if input.shape != [TWIST_DIM] {
        return Err(SlipMpcError::shape(name, "a number or [6]", input.shape_text()).into());
    }
    let v = input.into_f64();
    let mut out = [0.0; 6];
    out.copy_from_slice(&v);
    Ok(out)
}

/// Declares the Python `OptimiserConfig`: each setting's name, type, reader and doc once; the
/// struct, its getters, the keyword parser, the key list and `to_dict` all come from it.
macro_rules! optimiser_config {
    ($( $(#[doc = $doc:literal])* $field:ident : $ty:ty = $read:expr ;)*) => {
        /// Settings of the trajectory controllers' optimiser and Gaussian basis (immutable).
        ///
        /// `OptimiserConfig(**settings)` starts from the defaults; `replace(**changes)` returns a
        /// copy. Unknown names and out-of-range values raise `ParameterError`.
        #[pyclass(name = "OptimiserConfig", module = "slipmpc", frozen, eq, get_all)]
        #[derive(Debug, Clone, PartialEq)]
        struct PyOptimiserConfig {
            $( $(#[doc = $doc])* $field: $ty, )*
        }

        /// The settings' names, in declaration order.
        const CONFIG_KEYS: &[&str] = &[$(stringify!($field)),*];

        impl PyOptimiserConfig {
            /// Sets `key` from a Python value; false for an unknown key.
            fn set(&mut self, key: &str, value: &Bound<'_, PyAny>) -> PyResult<bool> {
                match key {
                    $( stringify!($field) => self.$field = ($read)(key, value)?, )*
                    _ => return Ok(false),
                }
                Ok(true)
            }

            fn dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
                let d = PyDict::new(py);
                $( d.set_item(stringify!($field), self.$field.clone())?; )*
                Ok(d)
            }

            /// A hash that equal configs share (`eq` compares the fields).
            fn hash_value(&self) -> u64 {
                let mut h = std::collections::hash_map::DefaultHasher::new();
                $( ConfigHash::feed(&self.$field, &mut h); )*
                std::hash::Hasher::finish(&h)
            }
        }
    };
}

/// A setting's contribution to [`PyOptimiserConfig`]'s hash: floats by their bits, with −0.0
/// as +0.0, which compare equal (NaN is never a setting).
trait ConfigHash {
    fn feed(&self, h: &mut std::collections::hash_map::DefaultHasher);
}

impl ConfigHash for f64 {
    fn feed(&self, h: &mut std::collections::hash_map::DefaultHasher) {
        std::hash::Hash::hash(&(self + 0.0).to_bits(), h);
    }
}

impl ConfigHash for [f64; 6] {
    fn feed(&self, h: &mut std::collections::hash_map::DefaultHasher) {
        for v in self {
            v.feed(h);
        }
    }
}

impl ConfigHash for Option<f64> {
    fn feed(&self, h: &mut std::collections::hash_map::DefaultHasher) {
        std::hash::Hash::hash(&self.is_some(), h);
        if let Some(v) = self {
            v.feed(h);
        }
    }
}

macro_rules! hash_as_is {
    ($($t:ty),*) => {$(
        impl ConfigHash for $t {
            fn feed(&self, h: &mut std::collections::hash_map::DefaultHasher) {
                std::hash::Hash::hash(self, h);
            }
        }
    )*};
}
hash_as_is!(usize, u64, bool);

optimiser_config! {
    /// Candidates of the first iteration.
    samples: usize = |k: &str, v: &Bound<'_, PyAny>| count_in(k, v, MAX_SAMPLES);
    /// Iterations per control step.
    iterations: usize = |k: &str, v: &Bound<'_, PyAny>| count_in(k, v, MAX_ITERATIONS);
    /// Elites that set the next sampling distribution.
    elites: usize = |k: &str, v: &Bound<'_, PyAny>| count_in(k, v, MAX_SAMPLES);
    /// The population is divided by this each iteration (≥ 1).
    shrink: f64 = number;
    /// Fraction of the elites carried into the next iteration.
    keep_elites: f64 = number;
    /// Noise colour β across the basis functions (0 white, 2 Brownian).
    noise_colour: f64 = number;
    /// Initial spread of each weight column: [ρ_v (m/s), θ_v, φ_v (rad), ρ_w (rad/s), θ_w, φ_w (rad)].
    initial_std: [f64; 6] = six;
    /// Lower bound on the spread, as a fraction of initial_std.
    min_std_fraction: f64 = number;
    /// Weight of the previous distribution in the update (iCEM's α).
    momentum: f64 = number;
    /// A step is predicted to slip when its probability is ≥ this; None: the models' calibrated threshold.
    threshold: Option<f64> = optional_number;
    /// Per-step twist change bounds lb < 0 (m/s, rad/s per control step).
    lower: [f64; 6] = six;
    /// Per-step twist change bounds ub > 0.
    upper: [f64; 6] = six;
    /// Start each search from the previous step's solution shifted by one step.
    warm_start: bool = flag;
    /// Seed of the sampler.
    seed: u64 = seed;
    /// κ of an ensemble's upper bound on slip, mean + κ·std of its members.
    uncertainty: f64 = number;
    /// How much lower a bent plan's largest predicted slip must be than the reference's for it to be executed.
    min_risk_reduction: f64 = number;
    /// A bend may not accelerate the hand harder than the reference (its largest twist change per step over the horizon, linear and angular).
    gentle_bends: bool = flag;
    /// A bend may make the hand faster than the reference (off: each step's linear speed is capped at the reference's).
    hasten: bool = flag;
    /// Basis functions n.
    n_basis: usize = |k: &str, v: &Bound<'_, PyAny>| count_in(k, v, MAX_N_BASIS);
    /// Horizon c in control steps.
    horizon: usize = |k: &str, v: &Bound<'_, PyAny>| count_in(k, v, MAX_HORIZON);
    /// Variance h of each Gaussian on normalised time.
    width: f64 = number;
}

impl Default for PyOptimiserConfig {
    fn default() -> Self {
        let c = OptimiserConfig::default();
        let b = GaussianBasis::default();
        Self {
            samples: c.samples,
            iterations: c.iterations,
            elites: c.elites,
            shrink: c.shrink,
            keep_elites: c.keep_elites,
            noise_colour: c.noise_colour,
            initial_std: c.initial_std,
            min_std_fraction: c.min_std_fraction,
            momentum: c.momentum,
            threshold: None,
            lower: c.lower,
            upper: c.upper,
            warm_start: c.warm_start,
            seed: c.seed,
            uncertainty: c.uncertainty,
            min_risk_reduction: c.min_risk_reduction,
            gentle_bends: c.gentle_bends,
            hasten: c.hasten,
            n_basis: b.n_basis(),
            horizon: b.horizon(),
            width: b.width(),
        }
    }
}

impl PyOptimiserConfig {
    /// The core's settings and basis; an unset threshold takes the core's default.
    fn core(&self) -> Result<(OptimiserConfig, GaussianBasis), SlipMpcError> {
        let c = OptimiserConfig {
            samples: self.samples,
            iterations: self.iterations,
            elites: self.elites,
            shrink: self.shrink,
            keep_elites: self.keep_elites,
            noise_colour: self.noise_colour,
            initial_std: self.initial_std,
            min_std_fraction: self.min_std_fraction,
            momentum: self.momentum,
            threshold: self
                .threshold
                .unwrap_or(OptimiserConfig::default().threshold),
            lower: self.lower,
            upper: self.upper,
            warm_start: self.warm_start,
            seed: self.seed,
            uncertainty: self.uncertainty,
            min_risk_reduction: self.min_risk_reduction,
            gentle_bends: self.gentle_bends,
            hasten: self.hasten,
        };
        c.validate()?;
        Ok((
            c,
            GaussianBasis::new(self.n_basis, self.horizon, self.width)?,
        ))
    }

    /// A copy with `changes` applied, checked as a whole.
    fn with(&self, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut out = self.clone();
        for (key, value) in changes.into_iter().flat_map(PyDictMethods::iter) {
            let key: String = key.extract()?;
            if !out.set(&key, &value)? {
                return Err(SlipMpcError::parameter(
                    "config",
                    format!("valid keys are {}", CONFIG_KEYS.join(", ")),
                    format!("unknown key {key:?}"),
                )
                .into());
            }
        }
        out.core()?;
        Ok(out)
    }
}

#[pymethods]
impl PyOptimiserConfig {
    #[new]
    #[pyo3(signature = (**settings))]
    fn new(settings: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Self::default().with(settings)
    }

    /// A copy with the given settings changed.
    #[pyo3(signature = (**changes))]
    fn replace(&self, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        self.with(changes)
    }

    /// The settings as a plain dict (the keyword arguments that rebuild this config).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.dict(py)
    }

    /// The names of the settings.
    #[classattr]
    fn keys(py: Python<'_>) -> PyResult<Py<PyTuple>> {
        Ok(PyTuple::new(py, CONFIG_KEYS)?.unbind())
    }

    fn __getnewargs_ex__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        Ok((PyTuple::empty(py), self.dict(py)?))
    }

    fn __hash__(&self) -> u64 {
        self.hash_value()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let d = self.dict(py)?;
        let mut parts = Vec::with_capacity(CONFIG_KEYS.len());
        for key in CONFIG_KEYS {
            if let Some(v) = d.get_item(key)? {
                parts.push(format!("{key}={}", repr(&v)));
            }
        }
        Ok(format!("OptimiserConfig({})", parts.join(", ")))
    }
}

enum AnyController {
    Split(TrajectoryController<SplitSlipModel>),
    Contract(TrajectoryController<ContractSlipModel>),
    Reactive(TrajectoryController<ReactiveAccelerationRule>),
}

/// The compiled controller (use `slipmpc.ProactiveController`, which finds the models and the
/// ONNX Runtime library).
///
/// Frozen, with the controller behind a mutex that `step` and `reset` only try: a second
/// thread entering while the first runs `step` (without the GIL) gets a ConcurrentUseError
/// saying so, where a `&mut self` method raised pyo3's bare "Already borrowed".
#[pyclass(name = "ControllerCore", module = "slipmpc._core", frozen)]
struct PyControllerCore {
    inner: Mutex<AnyController>,
    mode: &'static str,
    horizon: usize,
    config: PyOptimiserConfig,
}

fn f32_input(what: &str, obj: &Bound<'_, PyAny>, shape: &[usize]) -> PyResult<Vec<f32>> {
    let input = FloatInput::extract(what, obj)?;
    if input.shape != shape {
        return Err(SlipMpcError::shape(what, format_shape(shape), input.shape_text()).into());
    }
    Ok(input.into_f32()?)
}

impl PyControllerCore {
    /// The controller, unless another thread is in it.
    fn enter(&self, what: &str) -> Result<MutexGuard<'_, AnyController>, SlipMpcError> {
        match self.inner.try_lock() {
            Ok(guard) => Ok(guard),
            // A panic inside a step leaves buffers that the next step overwrites anyway.
            Err(TryLockError::Poisoned(poisoned)) => Ok(poisoned.into_inner()),
            Err(TryLockError::WouldBlock) => Err(SlipMpcError::InUse {
                what: what.to_owned(),
            }),
        }
    }

    /// `step`, or `follow` when `follow`, on the inputs, the GIL released while it runs.
    fn run(
        &self,
        py: Python<'_>,
        follow: bool,
        [tactile_context, robot_context, reference, observed]: [&Bound<'_, PyAny>; 4],
    ) -> PyResult<PyStepResult> {
        let tactile = f32_input("tactile_context", tactile_context, &[CONTEXT, TACTILE_DIM])?;
        let robot = f32_input("robot_context", robot_context, &[CONTEXT, TWIST_DIM])?;
        let reference = f32_input("reference", reference, &[self.horizon, TWIST_DIM])?;
        let observed = f32_input("observed", observed, &[TWIST_DIM])?;
        // Taken with the GIL held, released inside: the other thread sees it busy and fails
        // at once (no waiting on a lock while holding the GIL, so no deadlock).
        let mut guard = self.enter(if follow { "follow" } else { "step" })?;
        let controller: &mut AnyController = &mut guard; // the guard itself is not Send
        let result = py.detach(move || {
            let (t, r, x, o) = (&tactile, &robot, &reference, &observed);
            match controller {
                AnyController::Split(c) if follow => c.follow(t, r, x, o),
                AnyController::Split(c) => c.step(t, r, x, o),
                AnyController::Contract(c) if follow => c.follow(t, r, x, o),
                AnyController::Contract(c) => c.step(t, r, x, o),
                AnyController::Reactive(c) if follow => c.follow(t, r, x, o),
                AnyController::Reactive(c) => c.step(t, r, x, o),
            }
        })?;
        Ok(PyStepResult {
            inner: result,
            horizon: self.horizon,
        })
    }
}

fn precision(value: &str) -> Result<Precision, SlipMpcError> {
    match value {
        "fp32" => Ok(Precision::Fp32),
        "int8" => Ok(Precision::Int8),
        other => Err(SlipMpcError::parameter(
            "precision",
            "must be \"fp32\" or \"int8\"",
            format!("{other:?}"),
        )),
    }
}

#[pymethods]
impl PyControllerCore {
    /// `mode` "split": `model_a` = actp_encode.onnx, `model_b` = actp_rollout_slip.onnx
    /// (`precision` "int8": actp_rollout_slip_int8.onnx); "contract": `model_a` = actp.onnx,
    /// `model_b` = slip_classifier.onnx; "reactive": `model_a` = slip_classifier.onnx
    /// (`model_b` unused). `fused` (actp_slip.onnx, split mode only) checks the reference in
    /// one call on the fast path. Every file is checked before it is loaded (its stamp, kind,
    /// precision, horizon and weights: `slipmpc.model_files`).
    #[new]
    #[pyo3(
        signature = (runtime_library, mode, model_a, model_b, threads = None, config = None, fused = None, precision = "fp32"),
        text_signature = "(runtime_library, mode, model_a, model_b, threads=1, config=None, fused=None, precision='fp32')"
    )]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        runtime_library: PathBuf,
        mode: &str,
        model_a: PathBuf,
        model_b: PathBuf,
        threads: Option<&Bound<'_, PyAny>>,
        config: Option<&Bound<'_, PyOptimiserConfig>>,
        fused: Option<PathBuf>,
        precision: &str,
    ) -> PyResult<Self> {
        let config = config.map(|c| c.get().clone()).unwrap_or_default();
        let (core_config, basis) = config.core()?;
        // An integer, not a bool (True was 1 thread) nor 2**70 (an OverflowError).
        let threads = threads
            .map(|t| count_in("threads", t, 64))
            .transpose()?
            .unwrap_or(1);
        let precision = self::precision(precision)?;
        let horizon = basis.horizon();
        let mode = mode.to_owned();
        if precision == Precision::Int8 && mode != "split" {
            return Err(SlipMpcError::parameter(
                "precision",
                "\"int8\" needs mode \"split\" (the int8 graph is a rollout)",
                format!("mode {mode:?}"),
            )
            .into());
        }
        if fused.is_some() && mode != "split" {
            return Err(SlipMpcError::parameter(
                "fused",
                "only for mode \"split\" (whose fast path it checks in one call)",
                format!("mode {mode:?}"),
            )
            .into());
        }
        let inner = py.detach(move || -> Result<AnyController, SlipMpcError> {
            let env = load_runtime(&runtime_library)?;
            match mode.as_str() {
                "split" => {
                    let mut model =
                        SplitSlipModel::load(env, &model_a, &model_b, precision, horizon, threads)?;
                    if let Some(fused) = &fused {
                        model = model.with_fused(env, fused, threads)?;
                    }
                    Ok(AnyController::Split(TrajectoryController::new(
                        model,
                        &basis,
                        core_config,
                    )?))
                }
                "contract" => Ok(AnyController::Contract(TrajectoryController::new(
                    ContractSlipModel::load(env, &model_a, &model_b, horizon, threads)?,
                    &basis,
                    core_config,
                )?)),
                "reactive" => Ok(AnyController::Reactive(TrajectoryController::new(
                    ReactiveAccelerationRule::load(env, &model_a, horizon, threads)?,
                    &basis,
                    core_config,
                )?)),
                other => Err(SlipMpcError::parameter(
                    "mode",
                    "must be \"split\", \"contract\" or \"reactive\"",
                    other,
                )),
            }
        })?;
        let mode = match inner {
            AnyController::Split(_) => "split",
            AnyController::Contract(_) => "contract",
            AnyController::Reactive(_) => "reactive",
        };
        Ok(Self {
            inner: Mutex::new(inner),
            mode,
            horizon,
            config,
        })
    }

    /// One control step; see `slipmpc.ProactiveController.step`.
    fn step(
        &self,
        py: Python<'_>,
        tactile_context: &Bound<'_, PyAny>,
        robot_context: &Bound<'_, PyAny>,
        reference: &Bound<'_, PyAny>,
        observed: &Bound<'_, PyAny>,
    ) -> PyResult<PyStepResult> {
        self.run(
            py,
            false,
            [tactile_context, robot_context, reference, observed],
        )
    }

    /// One control step that executes the projected reference; see
    /// `slipmpc.ProactiveController.follow`.
    fn follow(
        &self,
        py: Python<'_>,
        tactile_context: &Bound<'_, PyAny>,
        robot_context: &Bound<'_, PyAny>,
        reference: &Bound<'_, PyAny>,
        observed: &Bound<'_, PyAny>,
    ) -> PyResult<PyStepResult> {
        self.run(
            py,
            true,
            [tactile_context, robot_context, reference, observed],
        )
    }

    /// Clears the warm start and re-seeds the sampler.
    fn reset(&self) -> PyResult<()> {
        match &mut *self.enter("reset")? {
            AnyController::Split(c) => c.reset(),
            AnyController::Contract(c) => c.reset(),
            AnyController::Reactive(c) => c.reset(),
        }
        Ok(())
    }

    /// "split", "contract" or "reactive".
    #[getter]
    fn mode(&self) -> &'static str {
        self.mode
    }

    /// The settings in force.
    #[getter]
    fn config(&self) -> PyOptimiserConfig {
        self.config.clone()
    }
}

/// What one control step decided.
#[pyclass(name = "StepResult", module = "slipmpc", frozen)]
struct PyStepResult {
    inner: StepResult,
    horizon: usize,
}

#[pymethods]
impl PyStepResult {
    /// The twist to command now, float32 [6] (m/s, rad/s).
    #[getter]
    fn command<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_numpy(py, self.inner.command.to_vec(), &[TWIST_DIM])
    }
    /// The planned (executed) twists over the horizon, float32 [horizon, 6].
    #[getter]
    fn plan<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_numpy(py, self.inner.plan.clone(), &[self.horizon, TWIST_DIM])
    }
    /// Predicted slip probability of the plan per horizon step, float32 [horizon].
    #[getter]
    fn slip_prob<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_numpy(py, self.inner.slip_prob.clone(), &[self.horizon])
    }
    /// ‖ζ‖² of the plan, the objective at the last iteration (0 on the fast path).
    #[getter]
    fn rov(&self) -> f64 {
        self.inner.rov
    }
    /// Optimiser iterations run (0 on the fast path).
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }
    /// Candidate plans evaluated, the reference included.
    #[getter]
    fn evaluations(&self) -> usize {
        self.inner.evaluations
    }
    /// Whether the plan is predicted slip-free at every horizon step.
    #[getter]
    fn feasible(&self) -> bool {
        self.inner.feasible
    }
    /// Whether the optimiser ran (False: the reference was predicted slip-free).
    #[getter]
    fn optimised(&self) -> bool {
        self.inner.optimised
    }
    /// Whether a bent plan replaced the reference (False on the fast path, when no plan was
    /// predicted safer than the reference by min_risk_reduction, and when the best plan found
    /// is the projected reference itself, bit for bit).
    #[getter]
    fn accepted(&self) -> bool {
        self.inner.accepted
    }
    /// Wall time of the step in Rust, ms.
    #[getter]
    fn elapsed_ms(&self) -> f64 {
        self.inner.elapsed_ms
    }
    /// Of which spent in ONNX Runtime (context, forward model, classifier), ms.
    #[getter]
    fn inference_ms(&self) -> f64 {
        self.inner.inference_ms
    }
    fn __repr__(&self) -> String {
        let r = &self.inner;
        // Python's spelling: True/False, and the command to 4 decimals as rov is.
        let truth = |b: bool| if b { "True" } else { "False" };
        let command: Vec<String> = r.command.iter().map(|v| format!("{v:.4}")).collect();
        format!(
            "StepResult(command=[{}], feasible={}, optimised={}, accepted={}, rov={:.4}, \
             iterations={}, evaluations={}, elapsed_ms={:.3}, inference_ms={:.3})",
            command.join(", "),
            truth(r.feasible),
            truth(r.optimised),
            truth(r.accepted),
            r.rov,
            r.iterations,
            r.evaluations,
            r.elapsed_ms,
            r.inference_ms
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Model files

/// Reads model file `path` and checks it as a graph of `kind`, for the controller's `horizon`
/// when given (`crate::model_file::ModelFile::verify`); returns its bytes (give these to ONNX
/// Runtime: they are what was checked) and its metadata (the stamp's entry left out).
#[pyfunction]
#[pyo3(signature = (path, kind, horizon = None))]
fn read_model_file<'py>(
    py: Python<'py>,
    path: PathBuf,
    kind: &str,
    horizon: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyDict>)> {
    let kind = GraphKind::from_name(kind).ok_or_else(|| {
        let names: Vec<&str> = GraphKind::ALL.iter().map(|k| k.name()).collect();
        SlipMpcError::parameter(
            "kind",
            format!("must be one of {}", names.join(", ")),
            format!("{kind:?}"),
        )
    })?;
    let horizon = horizon
        .filter(|h| !h.is_none())
        .map(|h| count_in("horizon", h, MAX_HORIZON))
        .transpose()?;
    let file = py.detach(move || -> Result<ModelFile, SlipMpcError> {
        let file = ModelFile::read(&path)?;
        file.verify(kind, horizon)?;
        Ok(file)
    })?;
    let metadata = PyDict::new(py);
    for (key, value) in file.metadata() {
        metadata.set_item(key, value)?;
    }
    Ok((PyBytes::new(py, file.bytes()), metadata))
}

/// `data` (an ONNX model's bytes) with a fresh weight stamp; `source` names it in errors.
/// Refuses models with non-finite weights or external data.
#[pyfunction]
#[pyo3(signature = (data, source = "model"))]
fn stamped_model<'py>(py: Python<'py>, data: &[u8], source: &str) -> PyResult<Bound<'py, PyBytes>> {
    let (data, source) = (data.to_vec(), source.to_owned());
    let out = py.detach(move || crate::model_file::stamped(&source, data))?;
    Ok(PyBytes::new(py, &out))
}

// ---------------------------------------------------------------------------------------------
// Module

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    let classes = exceptions(py)?;
    m.add("SlipMpcError", classes.base.bind(py))?;
    m.add("InputError", classes.input.bind(py))?;
    m.add("ShapeError", classes.shape.bind(py))?;
    m.add("DTypeError", classes.dtype.bind(py))?;
    m.add("NonFiniteError", classes.non_finite.bind(py))?;
    m.add("ParameterError", classes.parameter.bind(py))?;
    m.add("ModelFileError", classes.model_file.bind(py))?;
    m.add("OnnxRuntimeError", classes.runtime.bind(py))?;
    m.add("ConcurrentUseError", classes.in_use.bind(py))?;
    m.add("CONTEXT", CONTEXT)?;
    m.add("HORIZON", HORIZON)?;
    m.add("TACTILE_DIM", TACTILE_DIM)?;
    m.add("TWIST_DIM", TWIST_DIM)?;
    m.add("STATE_NAMES", PyTuple::new(py, STATE_NAMES)?)?;
    m.add(
        "DEFAULT_SLIP_THRESHOLD",
        OptimiserConfig::default().threshold,
    )?;
    m.add("STAMP_KEY", model_file::STAMP_KEY)?;
    m.add("KIND_KEY", model_file::KIND_KEY)?;
    m.add("PRECISION_KEY", model_file::PRECISION_KEY)?;
    m.add("HORIZON_KEY", model_file::HORIZON_KEY)?;
    m.add("MAX_LINEAR_TWIST", MAX_LINEAR_TWIST)?;
    m.add("MAX_ANGULAR_TWIST", MAX_ANGULAR_TWIST)?;
    m.add("MAX_TACTILE", MAX_TACTILE)?;
    m.add_class::<PyGaussianBasis>()?;
    m.add_class::<PyOptimiserConfig>()?;
    m.add_class::<PyControllerCore>()?;
    m.add_class::<PyStepResult>()?;
    m.add_function(wrap_pyfunction!(twist_to_spherical, m)?)?;
    m.add_function(wrap_pyfunction!(spherical_to_twist, m)?)?;
    m.add_function(wrap_pyfunction!(modulate, m)?)?;
    m.add_function(wrap_pyfunction!(project_acceleration, m)?)?;
    m.add_function(wrap_pyfunction!(read_model_file, m)?)?;
    m.add_function(wrap_pyfunction!(stamped_model, m)?)?;
    Ok(())
}
