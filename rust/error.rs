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
    #[error(
        "{what}: expected numbers (a float32, float64 or integer array, or a sequence of numbers), got {got}"
    )]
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
    /// A controller was entered from a second thread while a first was in it.
    #[error(
        "{what}: this controller is in use by another thread; a controller is not shared \
         between threads, each thread needs its own"
    )]
    InUse {
        /// What was called (`step`, `reset`).
        what: String,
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

/// A number for a message: plain when it reads well, else in scientific notation (`2e38`,
/// not 39 digits).
pub fn show_number<T: crate::Real>(v: T) -> String {
    // In `T`'s own shortest form: an f32 widened to f64 would show 3.0000000054977558e38.
    let magnitude = v.to_f64().abs();
    if magnitude != 0.0 && !(1e-4..1e6).contains(&magnitude) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Fails with [`SlipMpcError::NonFinite`] at the first NaN or infinity of twists `values`
/// (`[6]` or rows of 6), then with [`SlipMpcError::InvalidParameter`] naming `what`, the row,
/// the component and the value at the first component beyond
/// [`crate::contract::TWIST_LIMITS`]: far beyond any arm's speed, such a value is not a
/// measurement, and the spherical maps would overflow on it.
pub fn ensure_twists<T: crate::Real>(what: &str, values: &[T]) -> Result<()> {
    use crate::contract::{
        MAX_ANGULAR_TWIST, MAX_LINEAR_TWIST, PANDA_ANGULAR_SPEED, PANDA_LINEAR_SPEED,
        TWIST_COMPONENTS, TWIST_DIM, TWIST_LIMITS,
    };
    ensure_finite(what, values)?;
    let Some(index) = values
        .iter()
        .enumerate()
        .position(|(i, v)| v.to_f64().abs() > TWIST_LIMITS[i % TWIST_DIM])
    else {
        return Ok(());
    };
    let (name, unit) = TWIST_COMPONENTS[index % TWIST_DIM];
    let row = if values.len() > TWIST_DIM {
        format!(" at row {}", index / TWIST_DIM)
    } else {
        String::new()
    };
    Err(SlipMpcError::parameter(
        what,
        format!(
            "every linear component must be within ±{MAX_LINEAR_TWIST} m/s and every angular \
             one within ±{MAX_ANGULAR_TWIST} rad/s (10 × the Panda's Cartesian limits \
             {PANDA_LINEAR_SPEED} m/s, {PANDA_ANGULAR_SPEED} rad/s)"
        ),
        format!("{name} = {} {unit}{row}", show_number(values[index])),
    ))
}

/// Fails with [`SlipMpcError::NonFinite`] at the first NaN or infinity of tactile frames
/// `values` (rows of [`crate::contract::TACTILE_DIM`]), then with
/// [`SlipMpcError::InvalidParameter`] naming `what`, the row, the column and the value at the
/// first value beyond ±[`crate::contract::MAX_TACTILE`] N.
pub fn ensure_tactile<T: crate::Real>(what: &str, values: &[T]) -> Result<()> {
    use crate::contract::{MAX_TACTILE, TACTILE_DIM};
    ensure_finite(what, values)?;
    let Some(index) = values.iter().position(|v| v.to_f64().abs() > MAX_TACTILE) else {
        return Ok(());
    };
    Err(SlipMpcError::parameter(
        what,
        format!(
            "every value must be within ±{MAX_TACTILE} N (a uSkin taxel reads a few N; the \
             models take newtons, not raw counts)"
        ),
        format!(
            "{} at row {}, column {}",
            show_number(values[index]),
            index / TACTILE_DIM,
            index % TACTILE_DIM
        ),
    ))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twist_and_tactile_bounds_name_the_row_and_value() {
        assert!(ensure_twists("observed", &[1.7_f32, -1.7, 0.0, 2.5, -2.5, 0.0]).is_ok());
        assert!(ensure_twists("observed", &[17.0_f64, -17.0, 0.0, 25.0, -25.0, 0.0]).is_ok());
        let mut rows = vec![0.0_f32; 60];
        rows[3 * 6 + 4] = -2e38;
        let e = ensure_twists("reference", &rows)
            .err()
            .map(|e| e.to_string());
        let text = e.unwrap_or_default();
        assert!(text.starts_with("reference: "), "{text}");
        assert!(text.ends_with("got W_y = -2e38 rad/s at row 3"), "{text}");
        assert!(
            text.contains("±17 m/s") && text.contains("±25 rad/s"),
            "{text}"
        );
        // Just past the bound is out; NaN is a NonFinite error, as before.
        assert!(ensure_twists("observed", &[17.01_f64, 0.0, 0.0, 0.0, 0.0, 0.0]).is_err());
        assert!(matches!(
            ensure_twists("observed", &[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0]),
            Err(SlipMpcError::NonFinite { index: 1, .. })
        ));
        let mut frames = vec![0.5_f32; 480];
        assert!(ensure_tactile("tactile_context", &frames).is_ok());
        frames[2 * 48 + 17] = 1e6;
        let text = ensure_tactile("tactile_context", &frames)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(text.ends_with("got 1e6 at row 2, column 17"), "{text}");
        assert_eq!(show_number(0.25), "0.25");
        assert_eq!(show_number(3e38_f32), "3e38");
        assert_eq!(show_number(-2e-7_f64), "-2e-7");
    }
}
