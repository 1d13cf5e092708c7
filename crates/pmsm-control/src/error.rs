//! Typed errors: a bad configuration or a bad sample is refused, never
//! half-applied.

use core::fmt;

/// A configuration value that cannot work.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConfigError {
    /// The value must be finite and strictly positive.
    NotPositive {
        /// The field, by name.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The value must lie in the stated range.
    OutOfRange {
        /// The field, by name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// Lowest value accepted.
        min: f64,
        /// Highest value accepted.
        max: f64,
    },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::NotPositive { field, value } => {
                write!(f, "{field} must be finite and > 0, got {value}")
            }
            ConfigError::OutOfRange {
                field,
                value,
                min,
                max,
            } => write!(f, "{field} must lie in [{min}, {max}], got {value}"),
        }
    }
}

impl core::error::Error for ConfigError {}

/// A sensor sample or reference the controller refuses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InputError {
    /// A value is NaN or infinite.
    NotFinite {
        /// The field, by name.
        field: &'static str,
    },
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InputError::NotFinite { field } => write!(f, "{field} is not finite"),
        }
    }
}

impl core::error::Error for InputError {}

/// `Ok(value)` if finite and > 0.
pub(crate) fn positive(field: &'static str, value: f64) -> Result<f64, ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ConfigError::NotPositive { field, value })
    }
}

/// `Ok(value)` if finite and within `[min, max]`.
pub(crate) fn in_range(
    field: &'static str,
    value: f64,
    min: f64,
    max: f64,
) -> Result<f64, ConfigError> {
    if value.is_finite() && value >= min && value <= max {
        Ok(value)
    } else {
        Err(ConfigError::OutOfRange {
            field,
            value,
            min,
            max,
        })
    }
}
