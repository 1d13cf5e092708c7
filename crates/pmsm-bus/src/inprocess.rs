//! An in-process CAN bus: a broadcast medium between threads.
//!
//! Every endpoint has a bounded crossbeam queue. A sender walks a snapshot
//! of the endpoint list (an `Arc<[Slot]>`) and `try_send`s into each queue
//! whose filters accept the frame: no lock, no allocation. The snapshot is
//! refreshed only when endpoints come or go (a generation counter says so),
//! with `try_lock`, so a sender never waits on a lock.

use crate::events::HealthTracker;
use crate::injector::InjectorState;
use crate::timing::{frame_bits, BitTiming, BusLoadMeter};
use crate::{
    validate_frame, BusCondition, BusError, BusEvents, BusFaultInjector, BusMedium, BusStats,
    CanBus, IdFilter, RawFrame,
};
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TryRecvError, TrySendError};
use pmsm_protocol::any_accepts;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, TryLockError};
use std::time::{Duration, Instant};

/// When a receiver gets a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Delivery {
    /// As soon as it is sent.
    #[default]
    Immediate,
    /// Only after its transmission on a bus of the configured bit rate,
    /// frames queued one after another as on a real bus (needs `bit_timing`).
    AfterTransmission,
}

/// Configuration of an [`InProcessBus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InProcessConfig {
    /// Frames each endpoint's receive queue holds; beyond that, frames for
    /// it are dropped and counted (like a full socket buffer).
    pub queue_capacity: usize,
    /// Bit rate of the modelled bus; `None`: no bit rate (like vcan).
    pub bit_timing: Option<BitTiming>,
    /// When a frame reaches the receivers.
    pub delivery: Delivery,
}

impl Default for InProcessConfig {
    fn default() -> Self {
        InProcessConfig {
            queue_capacity: 1024,
            bit_timing: None,
            delivery: Delivery::Immediate,
        }
    }
}

impl InProcessConfig {
    fn validate(&self) -> Result<(), BusError> {
        if self.queue_capacity == 0 {
            return Err(BusError::InvalidConfig {
                reason: "queue_capacity must be at least 1",
            });
        }
        if let Some(t) = self.bit_timing {
            if t.bitrate_bps == 0 {
                return Err(BusError::InvalidConfig {
                    reason: "bitrate_bps must be positive",
                });
            }
        }
        if self.delivery == Delivery::AfterTransmission && self.bit_timing.is_none() {
            return Err(BusError::InvalidConfig {
                reason: "AfterTransmission delivery needs a bit_timing",
            });
        }
        Ok(())
    }
}

enum Envelope {
    Frame {
        frame: RawFrame,
        bits: u32,
        /// Nanoseconds since the medium's epoch; 0: deliver at once.
        due_ns: u64,
    },
    /// Wakes a blocked receiver when the bus closes.
    Close,
}

#[derive(Clone)]
struct Slot {
    endpoint_id: u64,
    filters: Arc<[IdFilter]>,
    queue: Sender<Envelope>,
    rx_queue_full: Arc<AtomicU64>,
    injector: Arc<InjectorState>,
}

struct Registry {
    slots: Arc<[Slot]>,
}

struct Medium {
    config: InProcessConfig,
    epoch: Instant,
    registry: Mutex<Registry>,
    /// Bumped (under the registry lock) whenever the endpoint list changes.
    generation: AtomicU64,
    next_endpoint_id: AtomicU64,
    closed: AtomicBool,
    frames_carried: AtomicU64,
    bits_carried: AtomicU64,
    /// End of the last reserved transmission, ns since `epoch`.
    busy_until_ns: AtomicU64,
}

impl Medium {
    fn lock_registry(&self) -> MutexGuard<'_, Registry> {
        // A panic elsewhere while holding it leaves a consistent list.
        self.registry.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn now_ns(&self) -> u64 {
        self.epoch.elapsed().as_nanos() as u64
    }

    /// Reserves the bus for `tx_ns` after whatever is already on it and
    /// returns when the transmission ends.
    fn reserve_bus(&self, tx_ns: u64) -> u64 {
        let now = self.now_ns();
        let mut busy = self.busy_until_ns.load(Ordering::Relaxed);
        loop {
            let end = busy.max(now) + tx_ns;
            match self.busy_until_ns.compare_exchange_weak(
                busy,
                end,
                Ordering::AcqRel,
                Ordering::Relaxed,
            ) {
                Ok(_) => return end,
                Err(current) => busy = current,
            }
        }
    }
}

/// A shared in-process CAN medium. Cheap to clone; every clone is the same
/// bus.
#[derive(Clone)]
pub struct InProcessBus {
    medium: Arc<Medium>,
}

impl InProcessBus {
    /// A new, empty bus. Panics never; a bad configuration (zero queue
    /// capacity, zero bit rate, AfterTransmission without a bit rate) is
    /// corrected to the nearest valid one: use [`InProcessBus::try_new`]
    /// to get an error instead.
    pub fn new(config: InProcessConfig) -> InProcessBus {
        let mut cfg = config;
        cfg.queue_capacity = cfg.queue_capacity.max(1);
        if cfg.bit_timing.is_some_and(|t| t.bitrate_bps == 0) {
            cfg.bit_timing = None;
        }
        if cfg.bit_timing.is_none() {
            cfg.delivery = Delivery::Immediate;
        }
        InProcessBus::build(cfg)
    }

    /// A new bus, or an error if the configuration is invalid.
    pub fn try_new(config: InProcessConfig) -> Result<InProcessBus, BusError> {
        config.validate()?;
        Ok(InProcessBus::build(config))
    }

    fn build(config: InProcessConfig) -> InProcessBus {
        let empty: Arc<[Slot]> = Arc::new([]);
        InProcessBus {
            medium: Arc::new(Medium {
                config,
                epoch: Instant::now(),
                registry: Mutex::new(Registry { slots: empty }),
                generation: AtomicU64::new(0),
                next_endpoint_id: AtomicU64::new(0),
                closed: AtomicBool::new(false),
                frames_carried: AtomicU64::new(0),
                bits_carried: AtomicU64::new(0),
                busy_until_ns: AtomicU64::new(0),
            }),
        }
    }

    /// A new node on this bus that receives the frames its filters accept
    /// (an empty slice accepts all; [`IdFilter::ACCEPT_NONE`] none).
    /// Setup only: this allocates and takes the registry lock.
    pub fn endpoint(&self, filters: &[IdFilter]) -> InProcessEndpoint {
        let medium = &self.medium;
        let (queue, rx) = crossbeam_channel::bounded(medium.config.queue_capacity);
        // The first blocking receive on a channel grows its waker list (a Vec
        // that never shrinks): grow it here, at set-up, so that it does not
        // happen in a real-time thread's first wait.
        crate::prime_receiver(&rx);
        let endpoint_id = medium.next_endpoint_id.fetch_add(1, Ordering::Relaxed);
        let rx_queue_full = Arc::new(AtomicU64::new(0));
        let injector = BusFaultInjector::default();
        let slot = Slot {
            endpoint_id,
            filters: filters.into(),
            queue,
            rx_queue_full: Arc::clone(&rx_queue_full),
            injector: Arc::clone(&injector.state),
        };
        let (snapshot, generation) = {
            let mut reg = medium.lock_registry();
            let mut slots: Vec<Slot> = reg.slots.to_vec();
            slots.push(slot);
            reg.slots = slots.into();
            let generation = medium.generation.fetch_add(1, Ordering::AcqRel) + 1;
            (Arc::clone(&reg.slots), generation)
        };
        InProcessEndpoint {
            medium: Arc::clone(medium),
            endpoint_id,
            rx,
            rx_queue_full,
            snapshot,
            snapshot_generation: generation,
            pending: None,
            stats: BusStats::default(),
            injector,
            health: HealthTracker::default(),
            rx_drops_seen: 0,
            down_reported: false,
        }
    }

    /// Closes the bus: later sends fail with `Closed`; receivers get the
    /// frames already queued, then `Closed` (blocked ones wake up).
    pub fn close(&self) {
        self.medium.closed.store(true, Ordering::Release);
        let reg = self.medium.lock_registry();
        for slot in reg.slots.iter() {
            // A full queue needs no wake-up: its receiver is not blocked.
            let _ = slot.queue.try_send(Envelope::Close);
        }
    }

    /// Whether [`InProcessBus::close`] was called.
    pub fn is_closed(&self) -> bool {
        self.medium.closed.load(Ordering::Acquire)
    }

    /// Its configuration (after the corrections of [`InProcessBus::new`]).
    pub fn config(&self) -> InProcessConfig {
        self.medium.config
    }

    /// Endpoints now attached.
    pub fn endpoint_count(&self) -> usize {
        self.medium.lock_registry().slots.len()
    }

    /// Frames put on this bus so far (each counted once, whoever got it).
    pub fn frames_carried(&self) -> u64 {
        self.medium.frames_carried.load(Ordering::Relaxed)
    }

    /// On-wire bit times of every frame put on this bus so far.
    pub fn bits_carried(&self) -> u64 {
        self.medium.bits_carried.load(Ordering::Relaxed)
    }

    /// Bus time a real bus at the configured rate spent on those frames.
    pub fn bus_time(&self) -> Option<Duration> {
        let t = self.medium.config.bit_timing?;
        Some(t.bus_time(self.bits_carried()))
    }

    /// A load meter whose window starts now (needs a bit timing).
    pub fn load_meter(&self) -> Option<BusLoadMeter> {
        let t = self.medium.config.bit_timing?;
        Some(BusLoadMeter::new(t, self.bits_carried(), Instant::now()))
    }
}

/// One node on an [`InProcessBus`]. `Send`: move it to its thread.
pub struct InProcessEndpoint {
    medium: Arc<Medium>,
    endpoint_id: u64,
    rx: Receiver<Envelope>,
    rx_queue_full: Arc<AtomicU64>,
    snapshot: Arc<[Slot]>,
    snapshot_generation: u64,
    /// Head of the queue when it is not due yet (AfterTransmission).
    pending: Option<(RawFrame, u32, u64)>,
    stats: BusStats,
    injector: BusFaultInjector,
    health: HealthTracker,
    /// `rx_queue_full` when events were last taken.
    rx_drops_seen: u64,
    /// The interface-down error was returned once by a receive.
    down_reported: bool,
}

impl InProcessEndpoint {
    /// Picks up a changed endpoint list; never waits for the lock.
    fn refresh_snapshot(&mut self) {
        let generation = self.medium.generation.load(Ordering::Acquire);
        if generation == self.snapshot_generation {
            return;
        }
        let reg = match self.medium.registry.try_lock() {
            Ok(reg) => reg,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => return, // next send retries
        };
        self.snapshot = Arc::clone(&reg.slots);
        self.snapshot_generation = self.medium.generation.load(Ordering::Acquire);
    }

    fn deliver(&mut self, frame: RawFrame, bits: u32) -> RawFrame {
        self.stats.frames_received += 1;
        self.stats.bits_received += u64::from(bits);
        self.health.traffic_ok();
        frame
    }

    /// Takes one envelope off the queue: a frame that is due, a frame
    /// that is not (kept as `pending`), or the close marker.
    fn accept(&mut self, envelope: Envelope) -> Result<Option<RawFrame>, BusError> {
        match envelope {
            Envelope::Close => Err(BusError::Closed),
            Envelope::Frame {
                frame,
                bits,
                due_ns,
            } => {
                if due_ns > 0 && due_ns > self.medium.now_ns() {
                    self.pending = Some((frame, bits, due_ns));
                    Ok(None)
                } else {
                    Ok(Some(self.deliver(frame, bits)))
                }
            }
        }
    }

    fn take_pending_if_due(&mut self) -> Option<RawFrame> {
        let (frame, bits, due_ns) = self.pending?;
        if due_ns > self.medium.now_ns() {
            return None;
        }
        self.pending = None;
        Some(self.deliver(frame, bits))
    }

    /// Frames waiting in this endpoint's queue.
    pub fn queued(&self) -> usize {
        self.rx.len() + usize::from(self.pending.is_some())
    }

    /// The handle that injects bus conditions (bus-off, interface down,
    /// ENOBUFS, error-passive, ...) into this endpoint.
    pub fn fault_injector(&self) -> BusFaultInjector {
        self.injector.clone()
    }

    /// Raises what the injector queued since the last call.
    fn poll_injector(&mut self) {
        let events = self.injector.state.take_pending();
        self.health.raise(events, &mut self.stats);
    }

    /// The error an injected condition makes of a send, counted.
    fn injected_send_error(&mut self) -> Option<BusError> {
        let state = &self.injector.state;
        if state.interface_down() {
            self.stats.io_errors += 1;
            self.stats.interface_down_errors += 1;
            self.health
                .raise(BusEvents::INTERFACE_DOWN, &mut self.stats);
            return Some(BusError::InterfaceDown {
                errno: libc::ENETDOWN,
            });
        }
        if state.bus_off() || state.tx_overrun() {
            self.stats.io_errors += 1;
            self.stats.tx_overruns += 1;
            self.health.raise(BusEvents::TX_OVERRUN, &mut self.stats);
            return Some(BusError::TxOverrun);
        }
        None
    }

    /// A receive on a down interface fails once (as a socket's pending
    /// ENETDOWN), then finds nothing.
    fn injected_receive_error(&mut self) -> Option<BusError> {
        if !self.injector.state.interface_down() {
            self.down_reported = false;
            return None;
        }
        if self.down_reported {
            return None;
        }
        self.down_reported = true;
        self.stats.io_errors += 1;
        self.stats.interface_down_errors += 1;
        Some(BusError::InterfaceDown {
            errno: libc::ENETDOWN,
        })
    }
}

impl CanBus for InProcessEndpoint {
    fn medium(&self) -> BusMedium {
        BusMedium::InProcess {
            modelled_bitrate_bps: self.medium.config.bit_timing.map(|t| t.bitrate_bps),
        }
    }

    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        validate_frame(frame)?;
        if self.medium.closed.load(Ordering::Acquire) {
            return Err(BusError::Closed);
        }
        self.poll_injector();
        if let Some(e) = self.injected_send_error() {
            return Err(e);
        }
        self.health.traffic_ok();
        self.refresh_snapshot();
        let bits = frame_bits(frame);
        let config = &self.medium.config;
        let due_ns = match (config.delivery, config.bit_timing) {
            (Delivery::AfterTransmission, Some(t)) => {
                self.medium.reserve_bus(t.bits_ns(u64::from(bits))).max(1)
            }
            _ => 0,
        };
        for slot in self.snapshot.iter() {
            if slot.endpoint_id == self.endpoint_id
                || !any_accepts(&slot.filters, frame.id)
                || slot.injector.deaf()
            {
                continue;
            }
            let envelope = Envelope::Frame {
                frame: *frame,
                bits,
                due_ns,
            };
            match slot.queue.try_send(envelope) {
                Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                Err(TrySendError::Full(_)) => {
                    slot.rx_queue_full.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        self.medium.frames_carried.fetch_add(1, Ordering::Relaxed);
        self.medium
            .bits_carried
            .fetch_add(u64::from(bits), Ordering::Relaxed);
        self.stats.frames_sent += 1;
        self.stats.bits_sent += u64::from(bits);
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        self.poll_injector();
        if let Some(e) = self.injected_receive_error() {
            return Err(e);
        }
        if self.pending.is_some() {
            return Ok(self.take_pending_if_due());
        }
        match self.rx.try_recv() {
            Ok(envelope) => self.accept(envelope),
            Err(TryRecvError::Empty) if self.medium.closed.load(Ordering::Acquire) => {
                Err(BusError::Closed)
            }
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => Err(BusError::Closed),
        }
    }

    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        loop {
            if let Some(frame) = self.try_recv()? {
                return Ok(Some(frame));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            if let Some((_, _, due_ns)) = self.pending {
                // The head is not due yet: nothing behind it can be either.
                let due = self.medium.epoch + Duration::from_nanos(due_ns);
                std::thread::sleep(due.min(deadline).saturating_duration_since(now));
                continue;
            }
            match self.rx.recv_deadline(deadline) {
                Ok(envelope) => {
                    if let Some(frame) = self.accept(envelope)? {
                        return Ok(Some(frame));
                    }
                }
                Err(RecvTimeoutError::Timeout) => return Ok(None),
                Err(RecvTimeoutError::Disconnected) => return Err(BusError::Closed),
            }
        }
    }

    fn stats(&self) -> BusStats {
        BusStats {
            rx_queue_full_drops: self.rx_queue_full.load(Ordering::Relaxed),
            ..self.stats
        }
    }

    fn take_events(&mut self) -> BusEvents {
        self.poll_injector();
        let drops = self.rx_queue_full.load(Ordering::Relaxed);
        if drops != self.rx_drops_seen {
            self.rx_drops_seen = drops;
            self.health
                .raise(BusEvents::RX_QUEUE_OVERFLOW, &mut self.stats);
        }
        self.health.take()
    }

    fn condition(&self) -> BusCondition {
        self.health.condition()
    }
}

impl Drop for InProcessEndpoint {
    fn drop(&mut self) {
        let mut reg = self.medium.lock_registry();
        let id = self.endpoint_id;
        let slots: Vec<Slot> = reg
            .slots
            .iter()
            .filter(|s| s.endpoint_id != id)
            .cloned()
            .collect();
        reg.slots = slots.into();
        self.medium.generation.fetch_add(1, Ordering::AcqRel);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u16, b: u8) -> RawFrame {
        RawFrame::new(id, &[b; 8]).unwrap()
    }

    #[test]
    fn config_errors_are_typed() {
        let bad = InProcessConfig {
            queue_capacity: 0,
            ..Default::default()
        };
        assert!(matches!(
            InProcessBus::try_new(bad),
            Err(BusError::InvalidConfig { .. })
        ));
        let bad = InProcessConfig {
            delivery: Delivery::AfterTransmission,
            ..Default::default()
        };
        assert!(InProcessBus::try_new(bad).is_err());
        // `new` repairs instead of failing.
        assert_eq!(
            InProcessBus::new(bad).config().delivery,
            Delivery::Immediate
        );
    }

    #[test]
    fn invalid_frame_is_refused_and_changes_nothing() {
        let bus = InProcessBus::new(InProcessConfig::default());
        let mut a = bus.endpoint(&[]);
        let mut b = bus.endpoint(&[]);
        let bad = RawFrame {
            id: 0x800,
            len: 1,
            data: [0; 8],
        };
        assert!(matches!(a.send(&bad), Err(BusError::InvalidFrame { .. })));
        let bad_len = RawFrame {
            id: 1,
            len: 9,
            data: [0; 8],
        };
        assert!(a.send(&bad_len).is_err());
        assert_eq!(a.stats(), BusStats::default());
        assert_eq!(b.try_recv().unwrap(), None);
        assert_eq!(bus.frames_carried(), 0);
    }

    #[test]
    fn dropped_endpoint_leaves_the_bus() {
        let bus = InProcessBus::new(InProcessConfig::default());
        let mut a = bus.endpoint(&[]);
        let b = bus.endpoint(&[]);
        assert_eq!(bus.endpoint_count(), 2);
        drop(b);
        assert_eq!(bus.endpoint_count(), 1);
        a.send(&frame(1, 1)).unwrap();
        // An endpoint added later hears frames sent after it joined.
        let mut c = bus.endpoint(&[]);
        a.send(&frame(2, 2)).unwrap();
        assert_eq!(c.try_recv().unwrap(), Some(frame(2, 2)));
        assert_eq!(c.try_recv().unwrap(), None);
    }

    #[test]
    fn close_delivers_queued_then_closed() {
        let bus = InProcessBus::new(InProcessConfig::default());
        let mut a = bus.endpoint(&[]);
        let mut b = bus.endpoint(&[]);
        a.send(&frame(3, 3)).unwrap();
        bus.close();
        assert!(matches!(a.send(&frame(3, 3)), Err(BusError::Closed)));
        assert_eq!(b.try_recv().unwrap(), Some(frame(3, 3)));
        assert!(matches!(b.try_recv(), Err(BusError::Closed)));
        let far = Instant::now() + Duration::from_secs(3600);
        assert!(matches!(a.recv_deadline(far), Err(BusError::Closed)));
    }

    #[test]
    fn close_wakes_a_blocked_receiver() {
        let bus = InProcessBus::new(InProcessConfig::default());
        let mut b = bus.endpoint(&[]);
        let waiter =
            std::thread::spawn(move || b.recv_deadline(Instant::now() + Duration::from_secs(3600)));
        std::thread::sleep(Duration::from_millis(20));
        bus.close();
        assert!(matches!(waiter.join().unwrap(), Err(BusError::Closed)));
    }

    #[test]
    fn after_transmission_serialises_the_bus() {
        let timing = BitTiming {
            bitrate_bps: 125_000,
        };
        let bus = InProcessBus::new(InProcessConfig {
            queue_capacity: 16,
            bit_timing: Some(timing),
            delivery: Delivery::AfterTransmission,
        });
        let mut a = bus.endpoint(&[]);
        let mut b = bus.endpoint(&[]);
        let f = frame(0x10, 0xA5);
        let start = Instant::now();
        for _ in 0..4 {
            a.send(&f).unwrap();
        }
        let far = Instant::now() + Duration::from_secs(10);
        for _ in 0..4 {
            assert_eq!(b.recv_deadline(far).unwrap(), Some(f));
        }
        // Four frames back to back at 125 kbit/s cannot arrive sooner than
        // four frame times (a lower bound, not a timing limit).
        assert!(start.elapsed() >= timing.frame_time(&f) * 4);
        assert_eq!(bus.bus_time(), Some(timing.frame_time(&f) * 4));
    }
}
