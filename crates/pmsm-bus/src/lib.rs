//! pmsm-bus: the CAN bus of pmsm-hil, with two backends carrying the very
//! same [`RawFrame`]s:
//! - [`SocketCanBus`]: a raw SocketCAN socket on a `can*`/`vcan*` interface,
//!   kernel acceptance filters, `ppoll` deadlines;
//! - [`InProcessBus`]: a broadcast medium between threads (the host has no
//!   CAN), bounded queues, optional bit-timing model.
//!
//! [`FaultyBus`] wraps either one with a deterministic [`FaultHook`] (drop,
//! corrupt, delay, duplicate, reorder, change the length, go silent, flood
//! with foreign ids) for reliability tests, configured by a [`FaultConfig`]
//! that parses from a textual spec (`drop=0.01,flood=2,seed=7`). Beyond frames, every node
//! reports typed bus conditions ([`BusEvents`], [`BusCondition`]):
//! SocketCAN from CAN error frames (bus-off, error-passive, restarts),
//! send and receive errors (interface down, ENOBUFS) and the socket's
//! `SO_RXQ_OVFL` drop counter; the in-process bus from a
//! [`BusFaultInjector`]. Per-frame paths allocate nothing
//! and take no lock.
//!
//! ```
//! use pmsm_bus::{BusMedium, CanBus, IdFilter, InProcessBus, InProcessConfig, RawFrame};
//!
//! let bus = InProcessBus::new(InProcessConfig::default());
//! let mut drive = bus.endpoint(&[IdFilter::exact(0x011)]);
//! let mut controller = bus.endpoint(&[IdFilter::exact(0x021)]);
//!
//! controller.send(&RawFrame::new(0x011, &[1, 2, 3]).unwrap()).unwrap();
//! let got = drive.try_recv().unwrap().expect("the drive's filter takes 0x011");
//! assert_eq!(got.payload(), &[1, 2, 3]);
//! // Nothing for the controller: its filter wants 0x021 only.
//! assert_eq!(controller.try_recv().unwrap(), None);
//! assert_eq!(controller.medium(), BusMedium::InProcess { modelled_bitrate_bps: None });
//! ```
//!
//! The same node on a SocketCAN interface (needs one, e.g. a vcan):
//!
//! ```no_run
//! use pmsm_bus::{CanBus, IdFilter, SocketCanBus};
//! use std::time::{Duration, Instant};
//!
//! let mut drive = SocketCanBus::open("vcan0", &[IdFilter::exact(0x011)])?;
//! if let Some(frame) = drive.recv_deadline(Instant::now() + Duration::from_millis(10))? {
//!     println!("{:#x}: {:?} on {}", frame.id, frame.payload(), drive.medium());
//! }
//! # Ok::<(), pmsm_bus::BusError>(())
//! ```
#![deny(missing_docs)]

mod error;
mod events;
mod fault;
mod fault_spec;
mod ifname;
mod injector;
mod inprocess;
mod medium;
mod socketcan_bus;
mod stats;
mod timing;

pub use error::BusError;
pub use events::{decode_error_frame, BusCondition, BusEvents};
pub use fault::{
    FaultAction, FaultConfig, FaultHook, FaultyBus, FaultyReceive, SeededFaults, SilenceWindow,
    XorShift64, MAX_FLOOD_FRAMES,
};
pub use fault_spec::{FaultSpecError, FAULT_SPEC_KEYS};
pub use ifname::{check_interface_name, MAX_IFNAME_LEN};
pub use injector::BusFaultInjector;
pub use inprocess::{Delivery, InProcessBus, InProcessConfig, InProcessEndpoint};
pub use medium::BusMedium;
pub use pmsm_protocol::{IdFilter, RawFrame};
pub use socketcan_bus::{SocketCanBus, MAX_SOCKET_FILTERS};
pub use stats::BusStats;
pub use timing::{frame_bits, worst_case_frame_bits, BitTiming, BusLoadMeter, UNSTUFFED_TAIL_BITS};

use std::time::Instant;

/// One node's view of a CAN bus.
pub trait CanBus: Send {
    /// Puts a frame on the bus. Never blocks; a full queue is
    /// `Err(BusError::QueueFull)` and the frame is not sent.
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError>;
    /// The next frame for this node, if one is there. Never blocks.
    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError>;
    /// The next frame for this node, waiting until `deadline` at most;
    /// `Ok(None)` when the deadline passed first.
    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError>;
    /// Counters since this node was opened.
    fn stats(&self) -> BusStats;
    /// What carries the frames, and its bit rate if it has one (for the
    /// bus budget).
    fn medium(&self) -> BusMedium;
    /// The bus events raised since the last call (bus-off, error-passive,
    /// interface down, transmit overrun, receive-queue drops, ...), each
    /// reported once; a real-time loop takes them once per period.
    /// Allocation-free. Error frames are read by `try_recv` and
    /// `recv_deadline` on the way to the next data frame: a node that
    /// receives regularly sees them within one receive.
    fn take_events(&mut self) -> BusEvents {
        BusEvents::NONE
    }
    /// The bus's last known condition, from the events seen so far.
    fn condition(&self) -> BusCondition {
        BusCondition::ErrorActive
    }
    /// True when the answers to a frame are computed inside `send` (an
    /// emulated drive served on the caller's thread): a receive then never
    /// waits for another thread or the kernel, and a lockstep loop on it
    /// never sleeps.
    fn answers_inline(&self) -> bool {
        false
    }
    /// When the last frame `try_recv` or `recv_deadline` returned reached
    /// this node, if the bus knows (SocketCAN: the kernel's receive stamp,
    /// taken when the frame was queued to the socket, however late the
    /// reader ran). A drive takes its sample at a Command's arrival, not
    /// at the moment its process got to read it.
    fn last_arrival(&self) -> Option<Instant> {
        None
    }
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }
    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        (**self).try_recv()
    }
    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        (**self).recv_deadline(deadline)
    }
    fn stats(&self) -> BusStats {
        (**self).stats()
    }
    fn medium(&self) -> BusMedium {
        (**self).medium()
    }
    fn take_events(&mut self) -> BusEvents {
        (**self).take_events()
    }
    fn condition(&self) -> BusCondition {
        (**self).condition()
    }
    fn answers_inline(&self) -> bool {
        (**self).answers_inline()
    }
    fn last_arrival(&self) -> Option<Instant> {
        (**self).last_arrival()
    }
}

/// Checks that a frame can go on a classical CAN bus with an 11-bit id.
pub(crate) fn validate_frame(frame: &RawFrame) -> Result<(), BusError> {
    if frame.id > pmsm_protocol::raw::MAX_STANDARD_ID || frame.len > 8 {
        return Err(BusError::InvalidFrame {
            id: frame.id,
            len: frame.len,
        });
    }
    Ok(())
}

/// Makes crossbeam's one-time lazy allocations for a receive on `rx` now,
/// without waiting: the calling thread's wait context and a place in the
/// channel's list of waiting receivers (a Vec that never shrinks). A
/// select registers the operation before it gives up, so even a select
/// that finds nothing ready makes both; a blocking receive would make them
/// only after a spin-and-yield backoff, which a loaded host can stretch
/// past any short deadline. `rx` must be empty (nothing is taken from it).
pub(crate) fn prime_receiver<T>(rx: &crossbeam_channel::Receiver<T>) {
    let mut select = crossbeam_channel::Select::new();
    select.recv(rx);
    if let Ok(ready) = select.try_select() {
        // Not reached for an empty channel; a selected operation must
        // still be completed.
        let _ = ready.recv(rx);
    }
}

/// Makes, on the calling thread, the one-time lazy allocation that the
/// in-process bus's first blocking receive would otherwise make there
/// (crossbeam's per-thread wait context), without waiting. A real-time
/// thread calls it at start-up, so its periodic body allocates nothing
/// from the first period.
pub fn prepare_thread_for_realtime() {
    let (_keep, rx) = crossbeam_channel::bounded::<()>(1);
    prime_receiver(&rx);
}
