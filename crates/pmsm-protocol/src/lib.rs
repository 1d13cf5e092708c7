//! pmsm-protocol: the wire protocol of pmsm-hil (see `docs/protocol.md`).
//!
//! Classical CAN, 11-bit ids (`function << 4 | node`), 8 data bytes per frame,
//! little-endian fixed point with the scalings of [`pmsm_core::scaling`].
//! Pure: no I/O, no allocation, `no_std`. Decoding is total.
//!
//! ```
//! use pmsm_core::VoltageVector;
//! use pmsm_protocol::{controller_rx_filters, Command, DecodeError, Frame, NodeId};
//!
//! let drive = NodeId::new(1).unwrap();
//! let raw = Frame::Command(Command::new(VoltageVector::V3, true, 7)).encode(drive);
//! assert_eq!(raw.id, 0x011);
//! // The controller's filters for that drive do not take its Commands.
//! assert!(!controller_rx_filters(drive).iter().any(|f| f.accepts(&raw)));
//! assert_eq!(
//!     Frame::decode(&raw),
//!     Ok((drive, Frame::Command(Command::new(VoltageVector::V3, true, 7))))
//! );
//!
//! // One flipped bit is caught by the CRC-16 over id and payload.
//! let mut bad = raw;
//! bad.data[0] ^= 0x01;
//! assert!(matches!(Frame::decode(&bad), Err(DecodeError::BadCrc { .. })));
//! ```
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]

pub mod bits;
pub mod budget;
pub mod command;
pub mod error;
pub mod feedback;
pub mod filter;
pub mod frame;
pub mod heartbeat;
pub mod id;
pub mod load;
pub mod raw;
pub mod sequence;
pub mod status;
mod wire;

pub use bits::{frame_bits, worst_case_frame_bits};
pub use budget::{BusBudget, BusKind, TrafficPlan};
pub use command::Command;
pub use error::DecodeError;
pub use feedback::Feedback;
pub use filter::{any_accepts, IdFilter};
pub use frame::Frame;
pub use heartbeat::{Heartbeat, NodeState};
pub use id::{
    can_id, controller_rx_filters, drive_rx_filters, load_stand_rx_filters, Function,
    InvalidNodeId, NodeId,
};
pub use load::{LoadCommand, LoadFeedback, LoadInstant, LoadState};
pub use raw::{RawFrame, MAX_STANDARD_ID};
pub use sequence::{
    check_sequence, freshness, Freshness, FreshnessFilter, SequenceError, SequenceTracker,
};
pub use status::{DriveState, DriveStatus, FaultFlags};
pub use wire::{crc16, crc8, FRAME_LEN};
