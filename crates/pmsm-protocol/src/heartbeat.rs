//! Heartbeat, CANopen-style at `0x700 | node`: the controller sends
//! `0x700` (node 0), each drive `0x700 | node`. The load stand's liveness is
//! its LoadFeedback stream (it shares the drive's node id, so it has no
//! heartbeat id of its own).
//!
//! | byte | bits | field |
//! |---|---|---|
//! | 0 | u8 | NMT state: 0x00 boot-up, 0x04 stopped, 0x05 operational, 0x7F pre-operational |
//! | 1..=2 | u16 LE | counter, +1 per heartbeat, wrapping |
//! | 3..=4 | u16 LE | run id: the run the sender is in (see below) |
//! | 5 | 0..=5 | the sender's latched fault bits ([`FaultFlags`]; a drive never sends 0 while one is latched; the controller sends 0) |
//! | 5 | 6..=7 | reserved, 0 |
//! | 6..=7 | u16 LE | CRC-16/CCITT-FALSE over the id and bytes 0..=5 |
//!
//! The drive acts on the controller's heartbeat (boot-up opens a run,
//! stopped closes it), the controller on the drive's: both are sealed.
//!
//! The run id names one run from the controller's boot-up to the drive's
//! acknowledgement of its end. The controller draws it (never 0) and
//! announces it in its boot-up; every heartbeat of the run carries it; the
//! drive echoes it in its boot-up answer, in its heartbeats and in its
//! "stopped" acknowledgement, and writes it into the run's trace. A
//! "stopped" whose run id is not the open run's is not that run's end: the
//! drive counts and ignores it, and so does a controller waiting for the
//! acknowledgement of its run. 0 is "no run" (a drive before its first
//! boot-up).

use crate::wire::{check_crc, get_u16, put_u16, seal};
use crate::{DecodeError, FaultFlags};

/// The CANopen NMT states, with their CANopen codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum NodeState {
    /// First heartbeat after start.
    #[default]
    BootUp = 0x00,
    /// Up, not taking part (a drive keeps its gates off).
    Stopped = 0x04,
    /// Running: the controller's loop runs / the drive follows Commands.
    Operational = 0x05,
    /// Up and configured, waiting to start.
    PreOperational = 0x7F,
}

impl NodeState {
    /// The state of a CANopen code, if it is one.
    pub const fn from_code(code: u8) -> Option<NodeState> {
        match code {
            0x00 => Some(NodeState::BootUp),
            0x04 => Some(NodeState::Stopped),
            0x05 => Some(NodeState::Operational),
            0x7F => Some(NodeState::PreOperational),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
/// Heartbeat: a node's state, a running counter and the run it is in.
pub struct Heartbeat {
    /// The sender's NMT state.
    pub state: NodeState,
    /// Heartbeats sent since the node started, wrapping.
    pub counter: u16,
    /// The run the heartbeat belongs to (0: none).
    pub run_id: u16,
    /// The sender's latched faults (a drive's; none for the controller).
    pub faults: FaultFlags,
}

impl Heartbeat {
    /// The 8 data bytes of the frame with id `id`, CRC included.
    pub fn to_bytes(&self, id: u16) -> [u8; 8] {
        let mut data = [0u8; 8];
        data[0] = self.state as u8;
        put_u16(&mut data, 1, self.counter);
        put_u16(&mut data, 3, self.run_id);
        data[5] = self.faults.bits();
        seal(id, &mut data);
        data
    }

    /// Decodes the 8 data bytes of the frame with id `id`: CRC, reserved
    /// bits, state.
    pub fn from_bytes(id: u16, data: &[u8; 8]) -> Result<Heartbeat, DecodeError> {
        check_crc(id, data)?;
        let faults = FaultFlags::from_bits(data[5]).ok_or(DecodeError::ReservedBitsSet)?;
        let state = NodeState::from_code(data[0]).ok_or(DecodeError::OutOfRange {
            field: "Heartbeat.state",
            value: data[0],
        })?;
        Ok(Heartbeat {
            state,
            counter: get_u16(data, 1),
            run_id: get_u16(data, 3),
            faults,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_id_and_counter_have_their_bytes() {
        let hb = Heartbeat {
            state: NodeState::Stopped,
            counter: 0x0102,
            run_id: 0xBEEF,
            faults: FaultFlags::NONE,
        };
        let data = hb.to_bytes(0x700);
        assert_eq!(data[..6], [0x04, 0x02, 0x01, 0xEF, 0xBE, 0x00]);
        assert_eq!(Heartbeat::from_bytes(0x700, &data), Ok(hb));
        // Another run's "stopped" differs in its sealed bytes.
        let other = Heartbeat {
            run_id: 0xBEEE,
            ..hb
        }
        .to_bytes(0x700);
        assert_ne!(other[6..], data[6..]);
    }
}
