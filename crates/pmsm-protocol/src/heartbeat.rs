//! Heartbeat, CANopen-style at `0x700 | node`: the controller sends
//! `0x700` (node 0), each drive `0x700 | node`. The load stand's liveness is
//! its LoadFeedback stream (it shares the drive's node id, so it has no
//! heartbeat id of its own).
//!
//! | byte | bits | field |
//! |---|---|---|
//! | 0 | u8 | NMT state: 0x00 boot-up, 0x04 stopped, 0x05 operational, 0x7F pre-operational |
//! | 1..=4 | u32 LE | counter, +1 per heartbeat, wrapping |
//! | 5 | 0..=5 | the sender's latched fault bits ([`FaultFlags`]; a drive never sends 0 while one is latched; the controller sends 0) |
//! | 5 | 6..=7 | reserved, 0 |
//! | 6..=7 | u16 LE | CRC-16/CCITT-FALSE over the id and bytes 0..=5 |
//!
//! The drive acts on the controller's heartbeat (boot-up opens a run,
//! stopped closes it), the controller on the drive's: both are sealed.

use crate::wire::{check_crc, seal};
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
/// Heartbeat: a node's state and a running counter.
pub struct Heartbeat {
    /// The sender's NMT state.
    pub state: NodeState,
    /// Heartbeats sent since the node started.
    pub counter: u32,
    /// The sender's latched faults (a drive's; none for the controller).
    pub faults: FaultFlags,
}

impl Heartbeat {
    /// The 8 data bytes of the frame with id `id`, CRC included.
    pub fn to_bytes(&self, id: u16) -> [u8; 8] {
        let mut data = [0u8; 8];
        data[0] = self.state as u8;
        data[1..5].copy_from_slice(&self.counter.to_le_bytes());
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
            counter: u32::from_le_bytes([data[1], data[2], data[3], data[4]]),
            faults,
        })
    }
}
