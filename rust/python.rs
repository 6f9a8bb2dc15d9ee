//! Python bindings (`slipmpc._core`). The only file with pyo3 in it: it converts arrays,
//! releases the GIL around the work, and maps [`SlipMpcError`] to Python exceptions in one
//! place ([`exception_for`]).
//!
//! Arrays: float32 and float64 ndarrays are computed in their own precision (float64 when the
//! inputs of one call mix the two); nested sequences of numbers are read as float64; any other
//! dtype is a `DTypeError`.

use numpy::{
    PyArray1, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

use crate::error::format_shape;
use crate::{
    AccelerationBounds, GaussianBasis, Modulator, Real, SlipMpcError, TWIST_DIM, spherical,
};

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
        Ok(Exceptions {
            shape: sub("ShapeError", "An array had the wrong shape.")?,
            dtype: sub(
                "DTypeError",
                "An array had an element type other than float32/float64.",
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

impl FloatInput {
    fn extract(what: &str, obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        let py = obj.py();
        let weak = obj.cast::<PyUntypedArray>().is_err();
        let array = if let Ok(array) = obj.cast::<PyUntypedArray>() {
            array.clone()
        } else {
            // Sequences and scalars are read as float64, as numpy would.
            let numpy = py.import("numpy")?;
            let converted = numpy
                .call_method1("asarray", (obj, numpy.getattr("float64")?))
                .map_err(|_| SlipMpcError::DType {
                    what: what.to_owned(),
                    got: format!("a {} that numpy cannot read as numbers", type_name(obj)),
                })?;
            converted.cast_into::<PyUntypedArray>()?
        };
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
        let input = Self { shape, data, weak };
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

    /// Values as f32; only called when every ndarray input of the call is float32.
    fn into_f32(self) -> Vec<f32> {
        match self.data {
            FloatData::F32(v) => v,
            FloatData::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        }
    }

    fn shape_text(&self) -> String {
        format_shape(&self.shape)
    }
}

fn owned<T: numpy::Element + Copy>(array: &PyReadonlyArrayDyn<'_, T>) -> Vec<T> {
    match array.as_slice() {
        Ok(slice) => slice.to_vec(),
        // Non-contiguous views (slices, transposes) are copied in logical order.
        Err(_) => array.as_array().iter().copied().collect(),
    }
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
        let values: Vec<Vec<f32>> = inputs.into_iter().map(FloatInput::into_f32).collect();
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

fn positive_count(name: &str, value: i64) -> Result<usize, SlipMpcError> {
    usize::try_from(value)
        .ok()
        .filter(|&v| v >= 1)
        .ok_or_else(|| SlipMpcError::parameter(name, "must be an integer ≥ 1", value))
}

#[pymethods]
impl PyGaussianBasis {
    #[new]
    #[pyo3(signature = (n_basis = 3, horizon = 10, width = 0.015))]
    fn new(n_basis: i64, horizon: i64, width: f64) -> PyResult<Self> {
        let inner = GaussianBasis::new(
            positive_count("n_basis", n_basis)?,
            positive_count("horizon", horizon)?,
            width,
        )?;
        Ok(Self { inner })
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
    let modulator = Modulator::new(basis, reference)?;
    let mut out =
        vec![T::ZERO; weights.len() / modulator.weights_len() * modulator.trajectory_len()];
    modulator.modulate_batch_into(weights, &mut out)?;
    Ok(out)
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
    m.add_class::<PyGaussianBasis>()?;
    m.add_function(wrap_pyfunction!(twist_to_spherical, m)?)?;
    m.add_function(wrap_pyfunction!(spherical_to_twist, m)?)?;
    m.add_function(wrap_pyfunction!(modulate, m)?)?;
    m.add_function(wrap_pyfunction!(project_acceleration, m)?)?;
    Ok(())
}
