//! CAN identifiers: a 7-bit function code above a 4-bit node id.
//!
//! `id = function << 4 | node`. Lower ids win arbitration, so the frames of
//! every period carry the lowest function codes.

use core::fmt;

use crate::filter::IdFilter;

/// A node number, 0..=15, in the low 4 bits of every identifier.
///
/// Drives (and the load stand paired with each drive) use 1..=15; node 0 is
/// the controller's own id, used only for its heartbeat (`0x700`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

/// A node number above 15.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidNodeId(pub u8);

impl fmt::Display for InvalidNodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "node id {} is not in 0..=15", self.0)
    }
}

impl core::error::Error for InvalidNodeId {}

impl NodeId {
    /// Largest node number.
    pub const MAX: u8 = 15;
    /// The controller (the bus's clock master): its heartbeat is `0x700`.
    pub const CONTROLLER: NodeId = NodeId(0);

    /// A node number, or an error above 15.
    pub const fn new(node: u8) -> Result<NodeId, InvalidNodeId> {
        if node <= Self::MAX {
            Ok(NodeId(node))
        } else {
            Err(InvalidNodeId(node))
        }
    }

    /// The node number.
    pub const fn get(self) -> u8 {
        self.0
    }

    /// The node of an identifier (its low 4 bits).
    #[inline]
    pub const fn of_id(id: u16) -> NodeId {
        NodeId((id & 0x0F) as u8)
    }
}

impl TryFrom<u8> for NodeId {
    type Error = InvalidNodeId;
    fn try_from(node: u8) -> Result<NodeId, InvalidNodeId> {
        NodeId::new(node)
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// The function code: the high 7 bits of the identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Function {
    /// Controller -> drive, once per period; the period's SYNC.
    Command = 0x01,
    /// Drive -> controller, once per period, answering a Command.
    Feedback = 0x02,
    /// Controller -> load stand, on change.
    LoadCommand = 0x03,
    /// Load stand -> controller, periodic.
    LoadFeedback = 0x04,
    /// Drive -> controller, slow (e.g. every 20 ms).
    DriveStatus = 0x05,
    /// Every node, CANopen-style (`0x700 | node`).
    Heartbeat = 0x70,
}

impl Function {
    /// Every function, in id order.
    pub const ALL: [Function; 6] = [
        Function::Command,
        Function::Feedback,
        Function::LoadCommand,
        Function::LoadFeedback,
        Function::DriveStatus,
        Function::Heartbeat,
    ];

    /// The 7-bit function code.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The function of an identifier, `None` for ids this protocol does not use
    /// (including ids wider than 11 bits).
    #[inline]
    pub const fn of_id(id: u16) -> Option<Function> {
        if id > crate::raw::MAX_STANDARD_ID {
            return None;
        }
        // One load instead of a chain of compares (every frame passes here).
        FUNCTION_OF_CODE[(id >> 4) as usize]
    }
}

/// The function of each 7-bit function code.
const FUNCTION_OF_CODE: [Option<Function>; 128] = {
    let mut table = [None; 128];
    let mut i = 0;
    while i < Function::ALL.len() {
        let f = Function::ALL[i];
        table[f.code() as usize] = Some(f);
        i += 1;
    }
    table
};

/// The 11-bit identifier of `function` for `node`.
#[inline]
pub const fn can_id(function: Function, node: NodeId) -> u16 {
    (function.code() as u16) << 4 | node.get() as u16
}

/// What the controller receives for drive `node`: its Feedback, DriveStatus,
/// the paired load stand's LoadFeedback, and the drive's heartbeat.
pub const fn controller_rx_filters(node: NodeId) -> [IdFilter; 4] {
    [
        IdFilter::exact(can_id(Function::Feedback, node)),
        IdFilter::exact(can_id(Function::DriveStatus, node)),
        IdFilter::exact(can_id(Function::LoadFeedback, node)),
        IdFilter::exact(can_id(Function::Heartbeat, node)),
    ]
}

/// What drive `node` receives: its Command and the controller's heartbeat.
pub const fn drive_rx_filters(node: NodeId) -> [IdFilter; 2] {
    [
        IdFilter::exact(can_id(Function::Command, node)),
        IdFilter::exact(can_id(Function::Heartbeat, NodeId::CONTROLLER)),
    ]
}

/// What the load stand paired with drive `node` receives: its LoadCommand
/// and the controller's heartbeat.
pub const fn load_stand_rx_filters(node: NodeId) -> [IdFilter; 2] {
    [
        IdFilter::exact(can_id(Function::LoadCommand, node)),
        IdFilter::exact(can_id(Function::Heartbeat, NodeId::CONTROLLER)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_of_node_one() {
        let n1 = NodeId::new(1).unwrap();
        assert_eq!(can_id(Function::Command, n1), 0x011);
        assert_eq!(can_id(Function::Feedback, n1), 0x021);
        assert_eq!(can_id(Function::LoadCommand, n1), 0x031);
        assert_eq!(can_id(Function::LoadFeedback, n1), 0x041);
        assert_eq!(can_id(Function::DriveStatus, n1), 0x051);
        assert_eq!(can_id(Function::Heartbeat, n1), 0x701);
        assert_eq!(can_id(Function::Heartbeat, NodeId::CONTROLLER), 0x700);
    }

    #[test]
    fn node_id_is_checked() {
        assert_eq!(NodeId::new(16), Err(InvalidNodeId(16)));
        assert_eq!(NodeId::try_from(15).map(NodeId::get), Ok(15));
    }

    #[test]
    fn function_of_every_id_inverts_can_id() {
        for function in Function::ALL {
            for node in 0..=NodeId::MAX {
                let node = NodeId::new(node).unwrap();
                let id = can_id(function, node);
                assert_eq!(Function::of_id(id), Some(function));
                assert_eq!(NodeId::of_id(id), node);
            }
        }
        assert_eq!(Function::of_id(0x000), None);
        assert_eq!(Function::of_id(0x060), None);
        assert_eq!(Function::of_id(0x800 | 0x011), None);
    }

    #[test]
    fn filters_pass_only_their_side() {
        let n1 = NodeId::new(1).unwrap();
        let n2 = NodeId::new(2).unwrap();
        let ctrl = controller_rx_filters(n1);
        let drive = drive_rx_filters(n1);
        let passes = |filters: &[IdFilter], id| filters.iter().any(|f| f.accepts_id(id));
        assert!(passes(&ctrl, can_id(Function::Feedback, n1)));
        assert!(!passes(&ctrl, can_id(Function::Feedback, n2)));
        assert!(!passes(&ctrl, can_id(Function::Command, n1)));
        assert!(passes(&drive, can_id(Function::Command, n1)));
        assert!(passes(&drive, 0x700));
        assert!(!passes(&drive, can_id(Function::Feedback, n1)));
        assert!(!passes(&drive, can_id(Function::Command, n2)));
        assert!(passes(&load_stand_rx_filters(n1), 0x031));
    }
}
