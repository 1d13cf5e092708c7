//! The typed messages and the codec between them and raw frames.

use crate::id::{can_id, Function, NodeId};
use crate::wire::FRAME_LEN;
use crate::{Command, DecodeError, DriveStatus, Feedback, Heartbeat, LoadCommand, LoadFeedback};
use crate::{RawFrame, MAX_STANDARD_ID};

/// One message of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Frame {
    /// Controller -> drive, every period.
    Command(Command),
    /// Drive -> controller, every period.
    Feedback(Feedback),
    /// Controller -> load stand, on change.
    LoadCommand(LoadCommand),
    /// Load stand -> controller.
    LoadFeedback(LoadFeedback),
    /// Drive -> controller, slow.
    DriveStatus(DriveStatus),
    /// Every node's liveness and NMT state.
    Heartbeat(Heartbeat),
}

impl Frame {
    /// The function code of this message.
    pub const fn function(&self) -> Function {
        match self {
            Frame::Command(_) => Function::Command,
            Frame::Feedback(_) => Function::Feedback,
            Frame::LoadCommand(_) => Function::LoadCommand,
            Frame::LoadFeedback(_) => Function::LoadFeedback,
            Frame::DriveStatus(_) => Function::DriveStatus,
            Frame::Heartbeat(_) => Function::Heartbeat,
        }
    }

    /// The raw frame for `node`: id `function << 4 | node`, 8 bytes, the
    /// CRC-16 over id and payload in bytes 6..=7 (all but Feedback).
    #[inline]
    pub fn encode(&self, node: NodeId) -> RawFrame {
        let id = can_id(self.function(), node);
        let data = match self {
            Frame::Command(m) => m.to_bytes(id),
            Frame::Feedback(m) => m.to_bytes(),
            Frame::LoadCommand(m) => m.to_bytes(id),
            Frame::LoadFeedback(m) => m.to_bytes(id),
            Frame::DriveStatus(m) => m.to_bytes(id),
            Frame::Heartbeat(m) => m.to_bytes(id),
        };
        RawFrame {
            id,
            len: FRAME_LEN,
            data,
        }
    }

    /// Total: any id, any length, any bytes give a message or a typed error.
    #[inline]
    pub fn decode(raw: &RawFrame) -> Result<(NodeId, Frame), DecodeError> {
        if raw.id > MAX_STANDARD_ID {
            return Err(DecodeError::UnknownId(raw.id));
        }
        let function = Function::of_id(raw.id).ok_or(DecodeError::UnknownId(raw.id))?;
        if raw.len != FRAME_LEN {
            return Err(DecodeError::WrongLength {
                expected: FRAME_LEN,
                got: raw.len,
            });
        }
        let (id, data) = (raw.id, &raw.data);
        let frame = match function {
            Function::Command => Frame::Command(Command::from_bytes(id, data)?),
            Function::Feedback => Frame::Feedback(Feedback::from_bytes(data)?),
            Function::LoadCommand => Frame::LoadCommand(LoadCommand::from_bytes(id, data)?),
            Function::LoadFeedback => Frame::LoadFeedback(LoadFeedback::from_bytes(id, data)?),
            Function::DriveStatus => Frame::DriveStatus(DriveStatus::from_bytes(id, data)?),
            Function::Heartbeat => Frame::Heartbeat(Heartbeat::from_bytes(id, data)?),
        };
        Ok((NodeId::of_id(raw.id), frame))
    }
}

macro_rules! from_message {
    ($($name:ident),*) => {
        $(impl From<$name> for Frame {
            fn from(m: $name) -> Frame {
                Frame::$name(m)
            }
        })*
    };
}

from_message!(
    Command,
    Feedback,
    LoadCommand,
    LoadFeedback,
    DriveStatus,
    Heartbeat
);
