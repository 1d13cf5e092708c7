//! Command: controller -> drive, once per period; the period's SYNC.
//!
//! | byte | bits | field |
//! |---|---|---|
//! | 0 | 0..=2 | voltage vector index 0..=7 |
//! | 0 | 3 | enable (0: the drive turns its gates off, its safe state) |
//! | 0 | 4 | fault reset: the drive clears its latched faults whose cause is gone |
//! | 0 | 5..=7 | reserved, 0 |
//! | 1 | 0..=7 | sequence (u8, rolling) |
//! | 2..=5 | all | reserved, 0 |
//! | 6..=7 | u16 LE | CRC-16/CCITT-FALSE over the id and bytes 0..=5 |

use pmsm_core::VoltageVector;

use crate::wire::{check_crc, reserved_zero, seal};
use crate::DecodeError;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
/// Command: the vector for the coming period, and whether to apply it.
pub struct Command {
    /// The vector to latch for the coming period (ignored when disabled).
    pub vector: VoltageVector,
    /// Disabled => the drive turns its gates off (its safe state), whatever
    /// the vector says.
    pub enable: bool,
    /// Rolling sequence number, +1 per period; the Feedback echoes it.
    pub sequence: u8,
    /// Fault reset (CiA 402 controlword bit 7): the drive clears its
    /// latched faults whose cause is gone. Enable alone clears nothing.
    pub fault_reset: bool,
}

impl Command {
    /// A command from its fields.
    pub const fn new(vector: VoltageVector, enable: bool, sequence: u8) -> Command {
        Command {
            vector,
            enable,
            sequence,
            fault_reset: false,
        }
    }

    /// The same command carrying the fault reset.
    pub const fn with_fault_reset(self) -> Command {
        Command {
            fault_reset: true,
            ..self
        }
    }

    /// A disabled command: the drive keeps its gates off.
    pub const fn safe(sequence: u8) -> Command {
        Command::new(VoltageVector::V0, false, sequence)
    }

    /// The vector a drive reports as latched for this command: the
    /// commanded one, or V0 when disabled (the wire has no code for gates
    /// off, see [`crate::Feedback`]).
    pub const fn effective_vector(&self) -> VoltageVector {
        if self.enable {
            self.vector
        } else {
            VoltageVector::V0
        }
    }

    /// The 8 data bytes of the frame with id `id`, CRC included.
    #[inline]
    pub fn to_bytes(&self, id: u16) -> [u8; 8] {
        let mut data = [0u8; 8];
        data[0] = self.vector.index() | (self.enable as u8) << 3 | (self.fault_reset as u8) << 4;
        data[1] = self.sequence;
        seal(id, &mut data);
        data
    }

    /// Decodes the 8 data bytes of the frame with id `id`: CRC, reserved
    /// bits, fields.
    #[inline]
    pub fn from_bytes(id: u16, data: &[u8; 8]) -> Result<Command, DecodeError> {
        check_crc(id, data)?;
        reserved_zero(u32::from(data[0]), 0xE0)?;
        reserved_zero(u32::from_le_bytes([data[2], data[3], data[4], data[5]]), !0)?;
        let index = data[0] & 0x07;
        let vector = VoltageVector::from_index(index).ok_or(DecodeError::BadVector(index))?;
        Ok(Command {
            vector,
            enable: data[0] & 0x08 != 0,
            sequence: data[1],
            fault_reset: data[0] & 0x10 != 0,
        })
    }
}
