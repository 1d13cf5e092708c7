//! What carries a bus's frames, as far as its capacity goes: only a real
//! CAN controller has a bit rate that traffic can exceed.

use std::fmt;

/// The medium under a [`CanBus`](crate::CanBus) node, for the bus budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusMedium {
    /// The in-process bus; `modelled_bitrate_bps` when it models bit
    /// timing ([`InProcessConfig::bit_timing`](crate::InProcessConfig)).
    InProcess {
        /// The modelled bit rate, bit/s, if any.
        modelled_bitrate_bps: Option<u32>,
    },
    /// A SocketCAN interface, with the bit rate its kernel driver reports:
    /// `None` for a vcan, which copies frames without a bit rate (and for
    /// an adapter that keeps its bit rate to itself, such as slcan).
    SocketCan {
        /// The interface's bit rate, bit/s, as the kernel reports it.
        bitrate_bps: Option<u32>,
    },
    /// A SocketCAN interface whose bit rate could not be read (netlink
    /// refused the query): whether the traffic fits is unknown.
    SocketCanUnreadable,
}

impl BusMedium {
    /// The bit rate the budget is computed for, if the medium has one.
    pub fn bitrate_bps(&self) -> Option<u32> {
        match *self {
            BusMedium::InProcess {
                modelled_bitrate_bps,
            } => modelled_bitrate_bps,
            BusMedium::SocketCan { bitrate_bps } => bitrate_bps,
            BusMedium::SocketCanUnreadable => None,
        }
    }

    /// A CAN controller whose bit rate is real: traffic above it is lost
    /// or late on the wire, so exceeding it deserves a warning.
    pub fn has_real_bitrate(&self) -> bool {
        matches!(
            self,
            BusMedium::SocketCan {
                bitrate_bps: Some(_)
            }
        )
    }
}

impl fmt::Display for BusMedium {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kbit = |bps: u32| f64::from(bps) / 1e3;
        match *self {
            BusMedium::InProcess {
                modelled_bitrate_bps: None,
            } => write!(f, "in-process bus (no bit rate)"),
            BusMedium::InProcess {
                modelled_bitrate_bps: Some(bps),
            } => write!(f, "in-process bus modelling {} kbit/s", kbit(bps)),
            BusMedium::SocketCan { bitrate_bps: None } => {
                write!(f, "SocketCAN interface without a bit rate (vcan)")
            }
            BusMedium::SocketCan {
                bitrate_bps: Some(bps),
            } => write!(f, "SocketCAN interface at {} kbit/s", kbit(bps)),
            BusMedium::SocketCanUnreadable => {
                write!(f, "SocketCAN interface of unknown bit rate")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_reported_interface_rate_is_real() {
        let can = BusMedium::SocketCan {
            bitrate_bps: Some(500_000),
        };
        assert!(can.has_real_bitrate());
        assert_eq!(can.bitrate_bps(), Some(500_000));
        assert_eq!(can.to_string(), "SocketCAN interface at 500 kbit/s");
        let modelled = BusMedium::InProcess {
            modelled_bitrate_bps: Some(1_000_000),
        };
        assert!(!modelled.has_real_bitrate());
        assert_eq!(modelled.bitrate_bps(), Some(1_000_000));
        for none in [
            BusMedium::InProcess {
                modelled_bitrate_bps: None,
            },
            BusMedium::SocketCan { bitrate_bps: None },
            BusMedium::SocketCanUnreadable,
        ] {
            assert!(!none.has_real_bitrate());
            assert_eq!(none.bitrate_bps(), None);
        }
    }
}
