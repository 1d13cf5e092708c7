//! Fault injection for reliability tests: a hook decides, per frame sent,
//! to deliver it (possibly changed: a flipped bit, another length), drop
//! it, delay it, send it twice or hold it back behind the next one, and
//! may add frames of a foreign node after it (a flood). [`FaultyBus`]
//! wraps any [`CanBus`] with one; [`SeededFaults`] is a deterministic hook
//! driven by a seed, configured by a [`FaultConfig`] (which parses from a
//! textual spec, see [`FaultConfig::from_str`](std::str::FromStr)).

use crate::{BusError, BusMedium, BusStats, CanBus, IdFilter, RawFrame};
use pmsm_protocol::Function;
use std::time::{Duration, Instant};

/// What happens to one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultAction {
    /// Send it (as the hook left it: a changed frame counts as corrupted,
    /// or as a length change when its DLC differs).
    Deliver,
    /// Lose it, as if the wire ate it.
    Drop,
    /// Send it this much later.
    Delay(Duration),
    /// Send it twice, back to back.
    Duplicate,
    /// Hold it back and send it right after the next frame that goes out
    /// (when a frame is already held, this one goes out first, then the
    /// held one).
    Reorder,
}

/// Decides the fate of each frame a [`FaultyBus`] sends. Runs on the
/// sender's real-time path: it must not allocate, lock or block.
pub trait FaultHook: Send {
    /// What happens to `frame`; the hook may change it in place (a corruption).
    fn on_frame(&mut self, frame: &mut RawFrame) -> FaultAction;

    /// After each [`on_frame`](FaultHook::on_frame): the frames a foreign
    /// node puts on the bus behind it, one per call until `None`. Default:
    /// none.
    fn next_foreign_frame(&mut self) -> Option<RawFrame> {
        None
    }
}

impl<F> FaultHook for F
where
    F: FnMut(&mut RawFrame) -> FaultAction + Send,
{
    fn on_frame(&mut self, frame: &mut RawFrame) -> FaultAction {
        self(frame)
    }
}

/// xorshift64* (Vigna): tiny, allocation-free, good enough for faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct XorShift64 {
    state: u64,
}

impl XorShift64 {
    /// A generator from a seed; any seed works (0 is mapped to a fixed
    /// non-zero state, since xorshift would stay at 0).
    pub fn new(seed: u64) -> XorShift64 {
        // SplitMix64 finaliser: nearby seeds give unrelated streams.
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        XorShift64 {
            state: if z == 0 { 0x2545_F491_4F6C_DD1D } else { z },
        }
    }

    /// The next number of the stream.
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [0, n) (0 when n is 0).
    pub fn below(&mut self, n: u32) -> u32 {
        (((self.next_u64() >> 32) * u64::from(n)) >> 32) as u32
    }
}

/// Frames dropped in a row from one frame on: the drive stops answering.
/// Frames are counted from 1 as the hook sees them (those `applies_to`
/// accepts).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SilenceWindow {
    /// The first frame dropped (1 = the first frame seen).
    pub from_frame: u64,
    /// How many frames in a row are dropped.
    pub frames: u64,
}

impl SilenceWindow {
    /// Whether the `n`-th frame (from 1) falls in the window.
    pub fn contains(&self, n: u64) -> bool {
        n >= self.from_frame && n - self.from_frame < self.frames
    }
}

/// Most foreign frames a flood adds after each frame.
pub const MAX_FLOOD_FRAMES: u32 = 64;

/// Random faults, reproducible from `seed`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultConfig {
    /// Chance that a frame is lost.
    pub drop_probability: f64,
    /// Chance that one payload bit of a frame is flipped.
    pub corrupt_probability: f64,
    /// How late a delayed frame is sent; `None`: no delays.
    pub delay: Option<Duration>,
    /// Chance that a frame is delayed by `delay`.
    pub delay_probability: f64,
    /// Chance that a frame is sent twice.
    pub duplicate_probability: f64,
    /// Chance that a frame is held back and sent after the next one.
    pub reorder_probability: f64,
    /// Chance that a frame's length (DLC) is changed to another in 0..=8:
    /// shortened (the bytes beyond cut) or lengthened (padded with zeros).
    pub length_probability: f64,
    /// Frames dropped in a row (the sender goes silent); `None`: never.
    pub silence: Option<SilenceWindow>,
    /// Foreign frames sent after each faulted frame: ids the protocol does
    /// not use (`pmsm_protocol::Function::of_id` is `None`), random length
    /// and payload. At most [`MAX_FLOOD_FRAMES`].
    pub flood_frames: u32,
    /// Only frames this filter accepts are faulted; `None`: all frames.
    pub applies_to: Option<IdFilter>,
    /// Seed of the random stream: the same seed gives the same faults.
    pub seed: u64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            drop_probability: 0.0,
            corrupt_probability: 0.0,
            delay: None,
            delay_probability: 0.0,
            duplicate_probability: 0.0,
            reorder_probability: 0.0,
            length_probability: 0.0,
            silence: None,
            flood_frames: 0,
            applies_to: None,
            seed: 1,
        }
    }
}

impl FaultConfig {
    /// `periods` control periods (`pmsm_core::SAMPLE_PERIOD_S` each), as a
    /// delay.
    pub fn delay_periods(periods: u32) -> Duration {
        Duration::from_secs_f64(f64::from(periods) * pmsm_core::SAMPLE_PERIOD_S)
    }

    /// Checks that every probability lies in [0, 1] and the flood is at
    /// most [`MAX_FLOOD_FRAMES`].
    pub fn validate(&self) -> Result<(), BusError> {
        let probability = |p: f64| (0.0..=1.0).contains(&p);
        if ![
            self.drop_probability,
            self.corrupt_probability,
            self.delay_probability,
            self.duplicate_probability,
            self.reorder_probability,
            self.length_probability,
        ]
        .into_iter()
        .all(probability)
        {
            return Err(BusError::InvalidConfig {
                reason: "fault probabilities must lie in [0, 1]",
            });
        }
        if self.flood_frames > MAX_FLOOD_FRAMES {
            return Err(BusError::InvalidConfig {
                reason: "a flood adds at most 64 frames after each frame",
            });
        }
        Ok(())
    }
}

/// Function codes (the id's high 7 bits) the protocol does not use.
const FOREIGN_CODES: usize = 128 - Function::ALL.len();

/// The `k`-th (from 0, below [`FOREIGN_CODES`]) function code the protocol
/// does not use.
fn foreign_code(k: u32) -> u16 {
    let mut left = k;
    for code in 0u16..128 {
        if Function::of_id(code << 4).is_none() {
            if left == 0 {
                return code;
            }
            left -= 1;
        }
    }
    0
}

/// The hook of a [`FaultConfig`]. Each faulted frame draws the same number
/// of random numbers whatever happens to it, so the decision for the n-th
/// frame depends only on the seed and n. The faults added after the
/// first three (duplicate, reorder, length) draw from a second stream and
/// the flood from a third, so a seed gives the same drops, corruptions and
/// delays as before they existed.
#[derive(Debug, Clone)]
pub struct SeededFaults {
    config: FaultConfig,
    rng: XorShift64,
    rng_more: XorShift64,
    rng_flood: XorShift64,
    frames_seen: u64,
    flood_left: u32,
}

impl SeededFaults {
    /// The hook of a checked configuration.
    pub fn new(config: FaultConfig) -> Result<SeededFaults, BusError> {
        config.validate()?;
        Ok(SeededFaults {
            config,
            rng: XorShift64::new(config.seed),
            rng_more: XorShift64::new(config.seed ^ 0x6D6F_7265_6661_756C),
            rng_flood: XorShift64::new(config.seed ^ 0x666C_6F6F_6466_6C64),
            frames_seen: 0,
            flood_left: 0,
        })
    }

    /// Its configuration.
    pub fn config(&self) -> &FaultConfig {
        &self.config
    }

    /// Frames the hook has faulted so far (those `applies_to` accepts).
    pub fn frames_seen(&self) -> u64 {
        self.frames_seen
    }
}

impl FaultHook for SeededFaults {
    fn on_frame(&mut self, frame: &mut RawFrame) -> FaultAction {
        self.flood_left = 0;
        if let Some(filter) = self.config.applies_to {
            if !filter.accepts(frame) {
                return FaultAction::Deliver;
            }
        }
        let drop_draw = self.rng.next_f64();
        let corrupt_draw = self.rng.next_f64();
        let delay_draw = self.rng.next_f64();
        let payload_bits = u32::from(frame.len.min(8)) * 8;
        let bit = self.rng.below(payload_bits.max(1));
        let duplicate_draw = self.rng_more.next_f64();
        let reorder_draw = self.rng_more.next_f64();
        let length_draw = self.rng_more.next_f64();
        // Another length in 0..=8: one of the eight that are not this one.
        let other_len = self.rng_more.below(8) as u8;
        self.frames_seen += 1;
        self.flood_left = self.config.flood_frames;
        if matches!(self.config.silence, Some(w) if w.contains(self.frames_seen)) {
            return FaultAction::Drop;
        }
        if drop_draw < self.config.drop_probability {
            return FaultAction::Drop;
        }
        if corrupt_draw < self.config.corrupt_probability && payload_bits > 0 {
            frame.data[(bit / 8) as usize] ^= 1 << (bit % 8);
        }
        if length_draw < self.config.length_probability {
            let len = frame.len.min(8);
            let new_len = if other_len >= len {
                other_len + 1
            } else {
                other_len
            };
            // Cut bytes go, added ones are zeros.
            frame.data[usize::from(new_len.min(len))..].fill(0);
            frame.len = new_len;
        }
        match self.config.delay {
            Some(delay) if delay_draw < self.config.delay_probability => {
                return FaultAction::Delay(delay)
            }
            _ => {}
        }
        if reorder_draw < self.config.reorder_probability {
            FaultAction::Reorder
        } else if duplicate_draw < self.config.duplicate_probability {
            FaultAction::Duplicate
        } else {
            FaultAction::Deliver
        }
    }

    fn next_foreign_frame(&mut self) -> Option<RawFrame> {
        if self.flood_left == 0 {
            return None;
        }
        self.flood_left -= 1;
        let code = foreign_code(self.rng_flood.below(FOREIGN_CODES as u32));
        let node = self.rng_flood.below(16) as u16;
        let len = self.rng_flood.below(9) as usize;
        let payload = self.rng_flood.next_u64().to_le_bytes();
        RawFrame::new(code << 4 | node, &payload[..len])
    }
}

#[derive(Debug, Clone, Copy)]
struct Delayed {
    due: Instant,
    order: u64,
    frame: RawFrame,
}

/// Frames a [`FaultyBus`] holds back at most, unless told otherwise.
pub const DEFAULT_DELAY_CAPACITY: usize = 256;

/// A [`CanBus`] whose sent frames pass through a [`FaultHook`] first.
///
/// Delayed frames wait in a fixed-capacity delay line and go out on the
/// first call into this bus (send, try_recv, recv_deadline) at or after
/// their due time; `recv_deadline` wakes up for them. A full delay line
/// loses the frame (counted). A frame held back for a reorder waits in a
/// single slot for the next frame sent. Foreign frames of a flood go out
/// behind the frame they follow, through the same inner bus.
pub struct FaultyBus<B: CanBus, H: FaultHook = SeededFaults> {
    inner: B,
    hook: H,
    held: Option<RawFrame>,
    delay_line: Vec<Delayed>,
    delay_capacity: usize,
    next_order: u64,
    faults: BusStats,
}

impl<B: CanBus, H: FaultHook> FaultyBus<B, H> {
    /// Wraps `inner`, with room for the default number of delayed frames.
    pub fn new(inner: B, hook: H) -> FaultyBus<B, H> {
        FaultyBus::with_delay_capacity(inner, hook, DEFAULT_DELAY_CAPACITY)
    }

    /// The delay line is allocated here, once.
    pub fn with_delay_capacity(inner: B, hook: H, delay_capacity: usize) -> FaultyBus<B, H> {
        FaultyBus {
            inner,
            hook,
            held: None,
            delay_line: Vec::with_capacity(delay_capacity),
            delay_capacity,
            next_order: 0,
            faults: BusStats::default(),
        }
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// The wrapped bus, mutably.
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// The hook, e.g. to change its faults between phases of a test.
    pub fn hook_mut(&mut self) -> &mut H {
        &mut self.hook
    }

    /// Frames held back now (delayed, or waiting for a reorder).
    pub fn delayed_frames(&self) -> usize {
        self.delay_line.len() + usize::from(self.held.is_some())
    }

    /// Gives back the inner bus; frames still delayed are lost.
    pub fn into_inner(self) -> B {
        self.inner
    }

    /// Sends `frame`, then the frame held back for a reorder (if any).
    fn send_now(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        let sent = self.inner.send(frame);
        if sent.is_ok() {
            if let Some(held) = self.held.take() {
                if self.inner.send(&held).is_err() {
                    self.faults.fault_delayed_lost += 1;
                }
            }
        }
        sent
    }

    fn next_due(&self) -> Option<Instant> {
        self.delay_line.iter().map(|d| d.due).min()
    }

    /// Sends every delayed frame that is due, earliest first.
    fn flush_due(&mut self, now: Instant) {
        loop {
            let earliest = self
                .delay_line
                .iter()
                .enumerate()
                .filter(|(_, d)| d.due <= now)
                .min_by_key(|(_, d)| (d.due, d.order))
                .map(|(i, _)| i);
            let Some(index) = earliest else { return };
            let delayed = self.delay_line.remove(index);
            if self.inner.send(&delayed.frame).is_err() {
                self.faults.fault_delayed_lost += 1;
            }
        }
    }
}

impl<B: CanBus, H: FaultHook> CanBus for FaultyBus<B, H> {
    fn medium(&self) -> BusMedium {
        self.inner.medium()
    }

    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        crate::validate_frame(frame)?;
        let now = Instant::now();
        self.flush_due(now);
        let mut faulted = *frame;
        let action = self.hook.on_frame(&mut faulted);
        // A hook must not make the frame unsendable.
        faulted.len = faulted.len.min(8);
        faulted.id &= pmsm_protocol::raw::MAX_STANDARD_ID;
        if faulted.len != frame.len {
            self.faults.fault_length_changes += 1;
        } else if faulted != *frame {
            self.faults.fault_corruptions += 1;
        }
        let sent = match action {
            FaultAction::Deliver => self.send_now(&faulted),
            FaultAction::Delay(d) if d.is_zero() => self.send_now(&faulted),
            FaultAction::Drop => {
                self.faults.fault_drops += 1;
                Ok(())
            }
            FaultAction::Delay(d) => {
                self.faults.fault_delays += 1;
                if self.delay_line.len() < self.delay_capacity {
                    self.delay_line.push(Delayed {
                        due: now + d,
                        order: self.next_order,
                        frame: faulted,
                    });
                    self.next_order += 1;
                } else {
                    self.faults.fault_delayed_lost += 1;
                }
                Ok(())
            }
            FaultAction::Duplicate => {
                let first = self.send_now(&faulted);
                if first.is_ok() && self.inner.send(&faulted).is_ok() {
                    self.faults.fault_duplicates += 1;
                }
                first
            }
            FaultAction::Reorder if self.held.is_none() => {
                self.faults.fault_reorders += 1;
                self.held = Some(faulted);
                Ok(())
            }
            FaultAction::Reorder => self.send_now(&faulted),
        };
        while let Some(foreign) = self.hook.next_foreign_frame() {
            if self.inner.send(&foreign).is_ok() {
                self.faults.fault_flood_frames += 1;
            }
        }
        sent
    }

    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        self.flush_due(Instant::now());
        self.inner.try_recv()
    }

    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        loop {
            let now = Instant::now();
            self.flush_due(now);
            let wake = self.next_due().map_or(deadline, |due| due.min(deadline));
            if let Some(frame) = self.inner.recv_deadline(wake)? {
                return Ok(Some(frame));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn stats(&self) -> BusStats {
        let mut s = self.inner.stats();
        s += self.faults;
        s
    }

    fn take_events(&mut self) -> crate::BusEvents {
        self.inner.take_events()
    }

    fn condition(&self) -> crate::BusCondition {
        self.inner.condition()
    }

    fn last_arrival(&self) -> Option<Instant> {
        self.inner.last_arrival()
    }

    fn answers_inline(&self) -> bool {
        self.inner.answers_inline()
    }
}

/// A [`CanBus`] whose received frames pass through the seeded faults of a
/// [`SeededFaults`] before the caller sees them: the receiving side of a
/// wire whose sender cannot be wrapped in a [`FaultyBus`] (a drive served
/// inline, on the caller's own thread). Dropped, duplicated, reordered
/// (held until the next frame received, then given after it), changed in
/// length or payload, and followed by foreign frames, as [`FaultyBus`]
/// does it on the sending side, with the same counters. Delays need the
/// sender's clock and are refused. Storage is allocated once, here.
pub struct FaultyReceive<B: CanBus> {
    inner: B,
    hook: SeededFaults,
    /// Frames ready for the caller, in order.
    ready: std::collections::VecDeque<RawFrame>,
    held: Option<RawFrame>,
    faults: BusStats,
}

impl<B: CanBus> FaultyReceive<B> {
    /// Wraps `inner`; refuses faults with a delay.
    pub fn new(inner: B, hook: SeededFaults) -> Result<FaultyReceive<B>, BusError> {
        if hook.config().delay.is_some() && hook.config().delay_probability > 0.0 {
            return Err(BusError::InvalidConfig {
                reason: "delays need the sender's clock: wrap the sender in a FaultyBus",
            });
        }
        Ok(FaultyReceive {
            inner,
            hook,
            // A frame, its duplicate, a held one and a flood behind them.
            ready: std::collections::VecDeque::with_capacity(3 + MAX_FLOOD_FRAMES as usize),
            held: None,
            faults: BusStats::default(),
        })
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// Puts one received frame through the faults.
    fn take(&mut self, frame: RawFrame) {
        let mut faulted = frame;
        let action = self.hook.on_frame(&mut faulted);
        faulted.len = faulted.len.min(8);
        faulted.id &= pmsm_protocol::raw::MAX_STANDARD_ID;
        if faulted.len != frame.len {
            self.faults.fault_length_changes += 1;
        } else if faulted != frame {
            self.faults.fault_corruptions += 1;
        }
        match action {
            FaultAction::Drop => self.faults.fault_drops += 1,
            FaultAction::Reorder if self.held.is_none() => {
                self.faults.fault_reorders += 1;
                self.held = Some(faulted);
            }
            FaultAction::Duplicate => {
                self.faults.fault_duplicates += 1;
                self.give(faulted);
                self.ready.push_back(faulted);
            }
            // Delays are refused at construction.
            FaultAction::Deliver | FaultAction::Delay(_) | FaultAction::Reorder => {
                self.give(faulted)
            }
        }
        while let Some(foreign) = self.hook.next_foreign_frame() {
            self.faults.fault_flood_frames += 1;
            self.ready.push_back(foreign);
        }
    }

    /// `frame` for the caller, then the one held back, if any.
    fn give(&mut self, frame: RawFrame) {
        self.ready.push_back(frame);
        if let Some(held) = self.held.take() {
            self.ready.push_back(held);
        }
    }
}

impl<B: CanBus> CanBus for FaultyReceive<B> {
    fn medium(&self) -> BusMedium {
        self.inner.medium()
    }

    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        self.inner.send(frame)
    }

    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        loop {
            if let Some(frame) = self.ready.pop_front() {
                return Ok(Some(frame));
            }
            match self.inner.try_recv()? {
                Some(frame) => self.take(frame),
                None => return Ok(None),
            }
        }
    }

    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        loop {
            if let Some(frame) = self.ready.pop_front() {
                return Ok(Some(frame));
            }
            match self.inner.recv_deadline(deadline)? {
                Some(frame) => self.take(frame),
                None => return Ok(None),
            }
        }
    }

    fn stats(&self) -> BusStats {
        let mut s = self.inner.stats();
        s += self.faults;
        s
    }

    fn take_events(&mut self) -> crate::BusEvents {
        self.inner.take_events()
    }

    fn condition(&self) -> crate::BusCondition {
        self.inner.condition()
    }

    // No `last_arrival`: a frame held back comes out after later ones, so
    // the inner bus's last arrival is not the returned frame's.

    fn answers_inline(&self) -> bool {
        self.inner.answers_inline()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames 0..n from one in-process endpoint to another, received
    /// through `FaultyReceive` with `spec`: the payload's first byte of
    /// each frame the receiver got, in order, and its counters.
    fn received_through(spec: &str, n: u8) -> (Vec<u8>, BusStats) {
        let bus = crate::InProcessBus::new(crate::InProcessConfig::default());
        let mut tx = bus.endpoint(&[]);
        let rx = bus.endpoint(&[]);
        let hook = SeededFaults::new(spec.parse().unwrap()).unwrap();
        let mut rx = FaultyReceive::new(rx, hook).unwrap();
        for i in 0..n {
            tx.send(&RawFrame::new(0x100, &[i, 0, 0, 0]).unwrap())
                .unwrap();
        }
        let mut got = Vec::new();
        while let Some(f) = rx.try_recv().unwrap() {
            got.push(f.data[0]);
        }
        (got, rx.stats())
    }

    #[test]
    fn faults_on_the_receiving_side_act_as_on_the_sending_side() {
        let (got, stats) = received_through("seed=1", 5);
        assert_eq!(got, [0, 1, 2, 3, 4]);
        assert_eq!(stats.fault_drops + stats.fault_reorders, 0);
        // Every frame duplicated.
        let (got, stats) = received_through("duplicate=1,seed=1", 3);
        assert_eq!(got, [0, 0, 1, 1, 2, 2]);
        assert_eq!(stats.fault_duplicates, 3);
        // Every frame held while none is: each odd one comes first.
        let (got, stats) = received_through("reorder=1,seed=1", 4);
        assert_eq!(got, [1, 0, 3, 2]);
        assert_eq!(stats.fault_reorders, 2);
        // A silence window of frames 2 and 3 (numbered from 1).
        let (got, stats) = received_through("silence=2+2,seed=1", 5);
        assert_eq!(got, [0, 3, 4]);
        assert_eq!(stats.fault_drops, 2);
        // Delays need the sender's clock.
        let bus = crate::InProcessBus::new(crate::InProcessConfig::default());
        let hook = SeededFaults::new("delay=1@2periods,seed=1".parse().unwrap()).unwrap();
        assert!(FaultyReceive::new(bus.endpoint(&[]), hook).is_err());
    }

    #[test]
    fn xorshift_is_reproducible_and_spread() {
        let mut a = XorShift64::new(42);
        let mut b = XorShift64::new(42);
        let mut c = XorShift64::new(43);
        let xs: Vec<u64> = (0..100).map(|_| a.next_u64()).collect();
        let ys: Vec<u64> = (0..100).map(|_| b.next_u64()).collect();
        assert_eq!(xs, ys);
        assert_ne!(xs[0], c.next_u64());
        let mut r = XorShift64::new(0);
        let mean = (0..10_000).map(|_| r.next_f64()).sum::<f64>() / 10_000.0;
        assert!((mean - 0.5).abs() < 0.02, "mean {mean}");
        assert!((0..1000).all(|_| r.below(7) < 7));
    }

    #[test]
    fn bad_probability_is_refused() {
        let cfg = FaultConfig {
            drop_probability: 1.5,
            ..Default::default()
        };
        assert!(matches!(
            SeededFaults::new(cfg),
            Err(BusError::InvalidConfig { .. })
        ));
        let nan = FaultConfig {
            corrupt_probability: f64::NAN,
            ..Default::default()
        };
        assert!(SeededFaults::new(nan).is_err());
    }

    #[test]
    fn delay_periods_are_sample_periods() {
        assert_eq!(FaultConfig::delay_periods(3), Duration::from_micros(150));
    }

    #[test]
    fn applies_only_to_filtered_ids() {
        let mut hook = SeededFaults::new(FaultConfig {
            drop_probability: 1.0,
            applies_to: Some(IdFilter::exact(0x100)),
            ..Default::default()
        })
        .unwrap();
        let mut other = RawFrame::new(0x101, &[1]).unwrap();
        let mut target = RawFrame::new(0x100, &[1]).unwrap();
        assert_eq!(hook.on_frame(&mut other), FaultAction::Deliver);
        assert_eq!(hook.on_frame(&mut target), FaultAction::Drop);
    }

    #[test]
    fn corruption_flips_exactly_one_payload_bit() {
        let mut hook = SeededFaults::new(FaultConfig {
            corrupt_probability: 1.0,
            seed: 7,
            ..Default::default()
        })
        .unwrap();
        for _ in 0..100 {
            let original = RawFrame::new(0x55, &[0xF0, 0x0F, 0x33]).unwrap();
            let mut f = original;
            assert_eq!(hook.on_frame(&mut f), FaultAction::Deliver);
            let flipped: u32 = f
                .data
                .iter()
                .zip(original.data.iter())
                .map(|(a, b)| (a ^ b).count_ones())
                .sum();
            assert_eq!(flipped, 1);
            assert_eq!(f.data[3..], [0; 5]);
            assert_eq!((f.id, f.len), (original.id, original.len));
        }
    }
}
