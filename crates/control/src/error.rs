//! Why a control computation refused its input: one error type for the crate, with a coarse
//! [`ErrorKind`] so that callers (CLI, processes) can map it to an exit code without matching
//! every variant.

use std::fmt;

/// Coarse classification of an [`Error`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// A parameter is out of its valid range (a config or scenario mistake).
    InvalidParameter,
    /// The robot cannot work in this pipe (cannot brace, or does not fit).
    Geometry,
    /// A fixed-capacity array would overflow.
    Capacity,
}

/// Errors of the control core.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// `field` has `value`, but must satisfy `expected`.
    InvalidParameter {
        /// Dotted name of the parameter, e.g. `robot.link_length_m` or `route.fittings[2].radius_m`.
        field: String,
        /// The offending value.
        value: f64,
        /// What would have been accepted.
        expected: String,
    },
    /// The robot cannot brace in the pipe, or does not fit in it.
    CannotBrace {
        /// Effective inner diameter after the wheel rim offset, m.
        effective_diameter_m: f64,
        /// Why.
        reason: String,
    },
    /// More items than a fixed-capacity array holds.
    Capacity {
        /// What overflowed.
        what: &'static str,
        /// How many were needed.
        needed: usize,
        /// How many fit.
        capacity: usize,
    },
}

impl Error {
    /// The coarse kind of this error.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::InvalidParameter { .. } => ErrorKind::InvalidParameter,
            Error::CannotBrace { .. } => ErrorKind::Geometry,
            Error::Capacity { .. } => ErrorKind::Capacity,
        }
    }

    /// An invalid parameter: `field` had `value`, `expected` says what it should be.
    pub fn param(field: impl Into<String>, value: f64, expected: impl Into<String>) -> Self {
        Error::InvalidParameter {
            field: field.into(),
            value,
            expected: expected.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidParameter {
                field,
                value,
                expected,
            } => {
                write!(f, "{field} = {value}: expected {expected}")
            }
            Error::CannotBrace {
                effective_diameter_m,
                reason,
            } => write!(
                f,
                "the robot cannot brace in this pipe (effective inner diameter {:.1} mm): {reason}",
                effective_diameter_m * 1e3
            ),
            Error::Capacity {
                what,
                needed,
                capacity,
            } => {
                write!(
                    f,
                    "too many {what}: {needed} needed, at most {capacity} supported"
                )
            }
        }
    }
}

impl std::error::Error for Error {}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive(field: &str, value: f64) -> Result<f64, Error> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::param(field, value, "a finite value > 0"))
    }
}

/// Checks that `value` is finite and ≥ 0.
pub(crate) fn non_negative(field: &str, value: f64) -> Result<f64, Error> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(Error::param(field, value, "a finite value >= 0"))
    }
}
