//! Errors of every bus backend.

use std::io;

/// What can go wrong on a bus. Every error leaves the bus as it was.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The named CAN interface does not exist (ENODEV).
    #[error(
        "CAN interface `{ifname}` not found (no such device): create it first \
         (e.g. `ip link add dev {ifname} type vcan && ip link set up {ifname}`); \
         if every name fails this way, this kernel has no CAN support at all \
         (then use the in-process bus, or the vcan VM harness)"
    )]
    InterfaceNotFound {
        /// The interface name given.
        ifname: String,
    },
    /// The interface exists but is not a CAN interface (e.g. `lo`, `eth0`).
    #[error(
        "`{ifname}` is not a CAN interface (link type {link_type}); name a CAN or vcan \
         interface (`ip -details link show type can` or `type vcan` lists them)"
    )]
    NotCanInterface {
        /// The interface named.
        ifname: String,
        /// Its link type (`ARPHRD_*`; 0 when the kernel did not say).
        link_type: u32,
    },
    /// The kernel has no SocketCAN (AF_CAN) support at all.
    #[error(
        "cannot open CAN interface `{ifname}`: this kernel has no SocketCAN support \
         (address family not supported); use the in-process bus, or the vcan VM harness"
    )]
    CanUnsupported {
        /// The interface name given.
        ifname: String,
    },
    /// The interface name cannot be a Linux interface name.
    #[error("invalid CAN interface name `{ifname}`: {reason}")]
    InvalidInterfaceName {
        /// The name given.
        ifname: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// More acceptance filters than a socket takes.
    #[error("{count} acceptance filters given, at most {max} are supported")]
    TooManyFilters {
        /// Filters given.
        count: usize,
        /// Filters a socket takes.
        max: usize,
    },
    /// A frame that cannot go on a classical CAN bus with an 11-bit id.
    #[error("invalid frame: id {id:#x}, len {len} (need id <= 0x7ff and len <= 8)")]
    InvalidFrame {
        /// Its identifier.
        id: u16,
        /// Its data length.
        len: u8,
    },
    /// A configuration value out of range.
    #[error("invalid bus configuration: {reason}")]
    InvalidConfig {
        /// Which value, and its range.
        reason: &'static str,
    },
    /// The transmit or receive queue is full; the frame was not taken.
    #[error("bus queue full: frame not sent")]
    QueueFull,
    /// The interface went down or away after the node opened it (ENETDOWN,
    /// ENXIO, ENODEV): nothing is sent or received until it is back up.
    /// Carries no name, so that the error allocates nothing on a
    /// real-time path: the node knows its interface.
    #[error(
        "CAN interface down or gone ({}): nothing is sent or received until it is up \
         again (`ip link set up IFNAME`)",
        std::io::Error::from_raw_os_error(*errno)
    )]
    InterfaceDown {
        /// What the kernel said (ENETDOWN, ENXIO or ENODEV; ENETDOWN from
        /// the in-process bus's injector).
        errno: i32,
    },
    /// The interface's transmit queue is full (ENOBUFS): nothing drains it
    /// (bus-off, no node acknowledging, or more traffic than the bit rate).
    /// The frame was not sent.
    #[error("CAN transmit queue overrun (ENOBUFS): frame not sent")]
    TxOverrun,
    /// The bus was closed; nothing more is carried.
    #[error("bus closed")]
    Closed,
    /// An operating-system error on a socket.
    #[error("CAN socket error while {context}: {source}")]
    Io {
        /// What the backend was doing.
        context: &'static str,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
}

impl BusError {
    /// The events this error stands for, for a node that reacts to
    /// [`BusEvents`](crate::BusEvents) rather than to each error.
    pub fn events(&self) -> crate::BusEvents {
        match self {
            BusError::InterfaceDown { .. } => crate::BusEvents::INTERFACE_DOWN,
            BusError::TxOverrun => crate::BusEvents::TX_OVERRUN,
            _ => crate::BusEvents::NONE,
        }
    }

    pub(crate) fn io(context: &'static str, source: io::Error) -> BusError {
        BusError::Io { context, source }
    }
}
