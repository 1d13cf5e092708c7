//! The CAN codec of `pmsm-protocol`.

use arbitrary::Arbitrary;
use pmsm_core::VoltageVector;
use pmsm_protocol::{
    frame_bits, worst_case_frame_bits, Command, DriveState, DriveStatus, FaultFlags, Feedback,
    Frame, Heartbeat, LoadCommand, LoadFeedback, LoadInstant, LoadState, NodeId, NodeState,
    RawFrame,
};

/// Bytes of a raw-frame input: id (u16 LE), len (u8), then up to 8 data
/// bytes (missing ones are zero). Inputs of any length are used.
pub const RAW_FRAME_INPUT_LEN: usize = 11;

/// A raw frame from fuzzer bytes, with every field unchecked: an id above
/// 11 bits, a length above 8 and data past the length all occur.
pub fn raw_frame_from_bytes(bytes: &[u8]) -> RawFrame {
    let byte = |i: usize| bytes.get(i).copied().unwrap_or(0);
    let mut data = [0u8; 8];
    for (i, d) in data.iter_mut().enumerate() {
        *d = byte(3 + i);
    }
    RawFrame {
        id: u16::from_le_bytes([byte(0), byte(1)]),
        len: byte(2),
        data,
    }
}

/// The corpus layout of a raw frame (the inverse of [`raw_frame_from_bytes`]).
pub fn raw_frame_to_bytes(raw: &RawFrame) -> [u8; RAW_FRAME_INPUT_LEN] {
    let mut out = [0u8; RAW_FRAME_INPUT_LEN];
    out[..2].copy_from_slice(&raw.id.to_le_bytes());
    out[2] = raw.len;
    out[3..].copy_from_slice(&raw.data);
    out
}

/// `Frame::decode` on any raw frame: never panics; what it accepts is a
/// well-formed frame, re-encodes to the very same frame (the codec is
/// canonical: one message, one bit pattern) and re-decodes equal.
pub fn check_decode(raw: &RawFrame) {
    // The bus-load arithmetic takes the same untrusted frames.
    let bits = frame_bits(raw);
    assert!(
        bits <= worst_case_frame_bits(raw.len),
        "{raw:?}: {bits} bits"
    );
    assert!(raw.payload().len() <= 8);
    match Frame::decode(raw) {
        Ok((node, frame)) => {
            assert_eq!(raw.len, 8, "accepted a frame of length {}", raw.len);
            let again = frame.encode(node);
            assert_eq!(&again, raw, "accepted {frame:?} from a non-canonical frame");
            assert_eq!(Frame::decode(&again), Ok((node, frame)));
        }
        Err(e) => {
            // The error's message is built from the frame's bytes too.
            use core::fmt::Write;
            let mut s = String::new();
            write!(s, "{e}").expect("formatting into a String");
            assert!(!s.is_empty());
        }
    }
}

/// One message of every kind, from fuzzer-chosen fields: values outside a
/// field's range are reduced into it (the typed messages cannot hold them).
#[derive(Debug, Arbitrary)]
pub enum AnyMessage {
    Command {
        vector: u8,
        enable: bool,
        sequence: u8,
        fault_reset: bool,
    },
    Feedback {
        i_a_raw: i16,
        i_b_raw: i16,
        angle_counts: u32,
        vector: u8,
        enabled: bool,
        fault: bool,
        sequence: u8,
    },
    LoadCommand {
        torque_target_raw: i16,
        rise_time_ms: u16,
        enable: bool,
        sequence: u8,
        instant_raw: u8,
    },
    LoadFeedback {
        torque_measured_raw: i16,
        torque_target_raw: i16,
        state: u8,
        sequence: u8,
    },
    DriveStatus {
        dc_bus_raw: u16,
        faults: u8,
        enabled: bool,
        watchdog_trips: u8,
        bad_frames: u8,
        sequence: u8,
    },
    Heartbeat {
        state: u8,
        counter: u16,
        run_id: u16,
        faults: u8,
    },
}

/// A message and the node it is sent for.
#[derive(Debug, Arbitrary)]
pub struct AnyAddressedMessage {
    pub node: u8,
    pub message: AnyMessage,
}

fn vector(index: u8) -> VoltageVector {
    VoltageVector::ALL[usize::from(index % 8)]
}

impl AnyMessage {
    /// The typed message; `Feedback`'s angle is given modulo one revolution
    /// when it is wider (the wire keeps 17 bits).
    pub fn to_frame(&self) -> Frame {
        match *self {
            AnyMessage::Command {
                vector: v,
                enable,
                sequence,
                fault_reset,
            } => Frame::Command(Command {
                fault_reset,
                ..Command::new(vector(v), enable, sequence)
            }),
            AnyMessage::Feedback {
                i_a_raw,
                i_b_raw,
                angle_counts,
                vector: v,
                enabled,
                fault,
                sequence,
            } => Frame::Feedback(Feedback {
                i_a_raw,
                i_b_raw,
                angle_counts: angle_counts % pmsm_core::scaling::ENCODER_COUNTS_PER_REV,
                latched_vector: vector(v),
                enabled,
                fault,
                sequence,
            }),
            AnyMessage::LoadCommand {
                torque_target_raw,
                rise_time_ms,
                enable,
                sequence,
                instant_raw,
            } => Frame::LoadCommand(LoadCommand {
                torque_target_raw,
                rise_time_ms,
                enable,
                sequence,
                instant: LoadInstant::from_raw(instant_raw % (LoadInstant::MAX_RAW + 1))
                    .expect("0..=MAX_RAW are instants"),
            }),
            AnyMessage::LoadFeedback {
                torque_measured_raw,
                torque_target_raw,
                state,
                sequence,
            } => Frame::LoadFeedback(LoadFeedback {
                torque_measured_raw,
                torque_target_raw,
                state: LoadState::from_code(state % 4).expect("0..=3 are load states"),
                sequence,
            }),
            AnyMessage::DriveStatus {
                dc_bus_raw,
                faults,
                enabled,
                watchdog_trips,
                bad_frames,
                sequence,
            } => Frame::DriveStatus(DriveStatus {
                dc_bus_raw,
                faults: FaultFlags::from_bits(faults & FaultFlags::ALL.bits())
                    .expect("masked to the defined bits"),
                state: if enabled {
                    DriveState::Enabled
                } else {
                    DriveState::Safe
                },
                watchdog_trips,
                bad_frames,
                sequence,
            }),
            AnyMessage::Heartbeat {
                state,
                counter,
                run_id,
                faults,
            } => Frame::Heartbeat(Heartbeat {
                state: [
                    NodeState::BootUp,
                    NodeState::Stopped,
                    NodeState::Operational,
                    NodeState::PreOperational,
                ][usize::from(state % 4)],
                counter,
                run_id,
                faults: FaultFlags::from_bits(faults & FaultFlags::ALL.bits())
                    .expect("masked to the defined bits"),
            }),
        }
    }
}

/// `decode(encode(x)) == x` for every valid message and node, and the
/// encoded frame is a full 8-byte frame with an 11-bit id.
pub fn check_encode(input: &AnyAddressedMessage) {
    let node = NodeId::new(input.node % (NodeId::MAX + 1)).expect("reduced into 0..=15");
    let frame = input.message.to_frame();
    let raw = frame.encode(node);
    assert_eq!(raw.len, 8);
    assert!(raw.id <= pmsm_protocol::MAX_STANDARD_ID);
    assert_eq!(Frame::decode(&raw), Ok((node, frame)), "{raw:?}");
    check_decode(&raw);
}
