//! Bit-timing model of a classical CAN bus: the exact length of a frame on
//! the wire (with stuffing), its transmission time, and the bus load.

use pmsm_protocol::RawFrame;
use std::time::{Duration, Instant};

// The bit arithmetic itself is the protocol crate's (one definition for the
// whole project); this module adds time and load on top of it.
pub use pmsm_protocol::bits::{frame_bits, worst_case_frame_bits};

/// Bits after the CRC sequence that are never stuffed: CRC delimiter, ACK
/// slot, ACK delimiter, 7 of end-of-frame and 3 of intermission.
pub const UNSTUFFED_TAIL_BITS: u32 = 1 + 1 + 1 + 7 + 3;

/// Bit rate of a modelled bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitTiming {
    /// The bit rate, bit/s.
    pub bitrate_bps: u32,
}

impl BitTiming {
    /// 1 Mbit/s, the fastest classical CAN.
    pub const CLASSICAL_1M: BitTiming = BitTiming {
        bitrate_bps: 1_000_000,
    };

    /// Time for `bits` bit times, in nanoseconds (0 for a zero bit rate).
    pub fn bits_ns(&self, bits: u64) -> u64 {
        if self.bitrate_bps == 0 {
            return 0;
        }
        // u128: no overflow for any realistic bit count.
        (u128::from(bits) * 1_000_000_000 / u128::from(self.bitrate_bps)) as u64
    }

    /// Time a frame takes on the bus.
    pub fn frame_time(&self, frame: &RawFrame) -> Duration {
        Duration::from_nanos(self.bits_ns(u64::from(frame_bits(frame))))
    }

    /// Bus time of `bits` bit times.
    pub fn bus_time(&self, bits: u64) -> Duration {
        Duration::from_nanos(self.bits_ns(bits))
    }

    /// The fraction of this bus that `frames_per_s` copies of `frame` need
    /// (above 1.0: the bus cannot carry them).
    pub fn load_at_rate(&self, frame: &RawFrame, frames_per_s: f64) -> f64 {
        if self.bitrate_bps == 0 {
            return f64::INFINITY;
        }
        f64::from(frame_bits(frame)) * frames_per_s / f64::from(self.bitrate_bps)
    }

    /// How many copies of `frame` per second this bus can carry at most.
    pub fn max_frame_rate(&self, frame: &RawFrame) -> f64 {
        f64::from(self.bitrate_bps) / f64::from(frame_bits(frame))
    }
}

/// Bus load over successive windows, from a running count of bits carried
/// (e.g. `InProcessBus::bits_carried` or the sum of `BusStats::bits_sent`).
#[derive(Debug, Clone, Copy)]
pub struct BusLoadMeter {
    timing: BitTiming,
    window_start: Instant,
    bits_at_start: u64,
}

impl BusLoadMeter {
    /// A meter whose first window starts now, at `total_bits` carried.
    pub fn new(timing: BitTiming, total_bits: u64, now: Instant) -> BusLoadMeter {
        BusLoadMeter {
            timing,
            window_start: now,
            bits_at_start: total_bits,
        }
    }

    /// The load over the window since the last call (or since `new`), as
    /// bus time used / wall time elapsed; starts the next window. `None`
    /// if no time has passed.
    pub fn update(&mut self, total_bits: u64, now: Instant) -> Option<f64> {
        let elapsed = now.checked_duration_since(self.window_start)?;
        if elapsed.is_zero() {
            return None;
        }
        let bits = total_bits.saturating_sub(self.bits_at_start);
        self.window_start = now;
        self.bits_at_start = total_bits;
        Some(self.timing.bus_time(bits).as_secs_f64() / elapsed.as_secs_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An independent, obviously-correct reference to check the protocol
    /// crate's count against: the frame as a list of levels, the CRC by
    /// long division, stuffed by building the stuffed list.
    fn reference_bits(frame: &RawFrame) -> u32 {
        let mut raw: Vec<u8> = Vec::new();
        let push = |raw: &mut Vec<u8>, v: u32, w: u32| {
            for i in (0..w).rev() {
                raw.push(((v >> i) & 1) as u8);
            }
        };
        push(&mut raw, 0, 1);
        push(&mut raw, u32::from(frame.id), 11);
        push(&mut raw, 0, 3);
        push(&mut raw, u32::from(frame.len), 4);
        for &b in frame.payload() {
            push(&mut raw, u32::from(b), 8);
        }
        // Long division by the generator, 15 zero bits appended.
        let mut dividend = raw.clone();
        dividend.extend([0u8; 15]);
        let generator: Vec<u8> = (0..16)
            .rev()
            .map(|i| ((0xC599u32 >> i) & 1) as u8)
            .collect();
        for i in 0..raw.len() {
            if dividend[i] == 1 {
                for (j, g) in generator.iter().enumerate() {
                    dividend[i + j] ^= g;
                }
            }
        }
        raw.extend_from_slice(&dividend[dividend.len() - 15..]);
        let mut stuffed: Vec<u8> = Vec::new();
        for &b in &raw {
            stuffed.push(b);
            let n = stuffed.len();
            if n >= 5 && stuffed[n - 5..].iter().all(|&x| x == b) {
                stuffed.push(1 - b);
            }
        }
        stuffed.len() as u32 + UNSTUFFED_TAIL_BITS
    }

    #[test]
    fn all_zero_frame_is_53_bits() {
        // 34 dominant bits (CRC of zeros is zero): stuff bits after 5, 10,
        // ..., 30 of them: 34 + 6 + 13.
        let f = RawFrame::new(0, &[]).unwrap();
        assert_eq!(frame_bits(&f), 53);
        assert_eq!(reference_bits(&f), 53);
    }

    #[test]
    fn matches_reference_and_bounds() {
        let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..2000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let len = (state % 9) as usize;
            let id = ((state >> 8) & 0x7FF) as u16;
            let bytes = (state >> 16).to_le_bytes();
            let f = RawFrame::new(id, &bytes[..len]).unwrap();
            let bits = frame_bits(&f);
            assert_eq!(bits, reference_bits(&f), "{f:?}");
            let unstuffed = 34 + 8 * len as u32 + UNSTUFFED_TAIL_BITS;
            assert!(bits >= unstuffed && bits <= worst_case_frame_bits(len as u8));
        }
        assert_eq!(worst_case_frame_bits(8), 135);
    }

    #[test]
    fn load_of_20khz_two_frames_exceeds_1mbit() {
        let f = RawFrame::new(0x101, &[0x55; 8]).unwrap();
        let load = BitTiming::CLASSICAL_1M.load_at_rate(&f, 40_000.0);
        assert!(load > 1.0, "load {load}");
        let expected = f64::from(frame_bits(&f)) * 40_000.0 / 1e6;
        assert!((load - expected).abs() < 1e-12);
        assert!(BitTiming::CLASSICAL_1M.max_frame_rate(&f) < 40_000.0);
    }

    #[test]
    fn meter_reports_bus_time_over_window() {
        let t = BitTiming::CLASSICAL_1M;
        let t0 = Instant::now();
        let mut m = BusLoadMeter::new(t, 1_000, t0);
        assert_eq!(m.update(1_000, t0), None);
        // 250 000 bits in half a second on a 1 Mbit/s bus: 50 %.
        let load = m.update(251_000, t0 + Duration::from_millis(500)).unwrap();
        assert!((load - 0.5).abs() < 1e-9);
    }
}
