//! Why a raw frame did not decode.

use core::fmt;

/// A raw frame that is not a valid message of this protocol. Decoding stops at
/// the first problem, checked in this order: id, length, CRC, reserved bits,
/// field values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// The identifier carries no function of this protocol (or is not 11-bit).
    UnknownId(u16),
    /// Every frame of this protocol has 8 data bytes.
    WrongLength {
        /// The length of every frame, 8.
        expected: u8,
        /// The length received.
        got: u8,
    },
    /// The integrity field (bytes 6..=7) does not match the CRC-16 of the
    /// id and bytes 0..=5.
    BadCrc {
        /// The CRC-16 of the id and bytes 0..=5 as received.
        computed: u16,
        /// The CRC-16 field received.
        received: u16,
    },
    /// A bit documented as reserved (must be zero) is set.
    ReservedBitsSet,
    /// A voltage-vector index above 7 (cannot happen in a 3-bit field; kept so
    /// a wider future layout stays total).
    BadVector(u8),
    /// An enumerated field holds a value with no meaning.
    OutOfRange {
        /// The field, as `Frame.field`.
        field: &'static str,
        /// The value received.
        value: u8,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::UnknownId(id) => write!(f, "unknown CAN id {id:#05x}"),
            DecodeError::WrongLength { expected, got } => {
                write!(f, "wrong length: expected {expected} bytes, got {got}")
            }
            DecodeError::BadCrc { computed, received } => write!(
                f,
                "bad CRC-16: computed {computed:#06x}, frame carries {received:#06x}"
            ),
            DecodeError::ReservedBitsSet => write!(f, "reserved bits set"),
            DecodeError::BadVector(v) => write!(f, "voltage vector index {v} is not in 0..=7"),
            DecodeError::OutOfRange { field, value } => {
                write!(f, "field {field} holds undefined value {value}")
            }
        }
    }
}

impl core::error::Error for DecodeError {}
