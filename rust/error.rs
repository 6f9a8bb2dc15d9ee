//! The crate's one error type. Every fallible function returns [`Result`]; the Python
//! bindings map each variant to one exception class in one place (`python.rs`).

use std::fmt;

/// Result alias used across the crate.
pub type Result<T> = std::result::Result<T, SlipMpcError>;

/// Everything that can go wrong in the core. Messages say what was expected and what came.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SlipMpcError {
    /// An array had the wrong shape (or a buffer the wrong length).
    #[error("{what}: expected shape {expected}, got {got}")]
    Shape {
        /// Which argument.
        what: String,
        /// The allowed shape(s), e.g. `[10, 6]` or `[..., 6]`.
        expected: String,
        /// The shape that came.
        got: String,
    },
    /// An input held NaN or ±inf.
    #[error("{what}: all values must be finite, found {value} at flat index {index}")]
    NonFinite {
        /// Which argument.
        what: String,
        /// Flat (row-major) index of the first non-finite value.
        index: usize,
        /// The value found there, as text (`NaN`, `inf`, `-inf`).
        value: String,
    },
    /// An array's element type is not one the core computes in (the bindings raise this).
    #[error("{what}: expected a float32 or float64 array, got {got}")]
    DType {
        /// Which argument.
        what: String,
        /// The element type (or Python type) that came.
        got: String,
    },
    /// A model file is missing, unreadable, or does not honour the I/O contract.
    #[error("model {path}: {reason}")]
    Model {
        /// The file.
        path: String,
        /// What is wrong and what is expected.
        reason: String,
    },
    /// ONNX Runtime could not be loaded or failed while running.
    #[error("ONNX Runtime: {reason}")]
    Runtime {
        /// What failed.
        reason: String,
    },
    /// A parameter was outside its allowed range.
    #[error("{name}: {allowed}, got {got}")]
    InvalidParameter {
        /// Parameter name.
        name: String,
        /// What is allowed, e.g. `must be > 0`.
        allowed: String,
        /// The value that came.
        got: String,
    },
}

impl SlipMpcError {
    /// Shorthand for [`SlipMpcError::Shape`].
    pub fn shape(what: &str, expected: impl fmt::Display, got: impl fmt::Display) -> Self {
        Self::Shape {
            what: what.to_owned(),
            expected: expected.to_string(),
            got: got.to_string(),
        }
    }

    /// Shorthand for [`SlipMpcError::InvalidParameter`].
    pub fn parameter(name: &str, allowed: impl fmt::Display, got: impl fmt::Display) -> Self {
        Self::InvalidParameter {
            name: name.to_owned(),
            allowed: allowed.to_string(),
            got: got.to_string(),
        }
    }
}

/// Formats a shape as `[a, b, c]`.
pub fn format_shape(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(ToString::to_string).collect();
    format!("[{}]", parts.join(", "))
}

/// Fails with [`SlipMpcError::NonFinite`] naming `what` at the first NaN or infinity.
pub fn ensure_finite<T: crate::Real>(what: &str, values: &[T]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(SlipMpcError::NonFinite {
            what: what.to_owned(),
            index,
            value: format!("{:?}", values[index]),
        }),
    }
}

/// Fails with [`SlipMpcError::Shape`] unless `len` is a multiple of `row` (a buffer of rows).
pub fn ensure_rows(what: &str, len: usize, row: usize) -> Result<usize> {
    if row == 0 || !len.is_multiple_of(row) {
        return Err(SlipMpcError::shape(
            what,
            format!("a multiple of {row} values ([..., {row}])"),
            format!("{len} values"),
        ));
    }
    Ok(len / row)
}
