//! Bits on the wire of a classical CAN base-format data frame.
//!
//! Layout: SOF(1) ID(11) RTR(1) IDE(1) r0(1) DLC(4) DATA(8n) CRC(15) | CRC
//! delimiter(1) ACK slot(1) ACK delimiter(1) EOF(7) IFS(3). Bit stuffing
//! (a complement bit after five equal bits) covers SOF through the CRC.

use crate::RawFrame;

/// Bits before the data field that are stuffed: SOF, id, RTR, IDE, r0, DLC.
const HEADER_BITS: u32 = 19;
const CRC_BITS: u32 = 15;
/// CRC delimiter, ACK slot, ACK delimiter, EOF, intermission.
const TRAILER_BITS: u32 = 1 + 1 + 1 + 7 + 3;
/// ISO 11898-1 CRC-15 generator x^15+x^14+x^10+x^8+x^7+x^4+x^3+1.
const CRC15_POLY: u16 = 0x4599;

/// Data bytes a frame puts on the wire (a corrupt `len` above 8 sends 8).
fn data_len(frame: &RawFrame) -> u8 {
    frame.len.min(8)
}

/// SOF, id, RTR, IDE, r0 and DLC as the 19 most significant bits are sent.
fn header(frame: &RawFrame) -> u32 {
    // SOF (bit 18), RTR, IDE and r0 are dominant (0).
    u32::from(frame.id & 0x7FF) << 7 | u32::from(data_len(frame))
}

/// The CRC-15 register after one more byte, per value of the register's
/// top byte xor the input byte: eight steps of the bit-serial register
/// below at once.
const CRC15_TABLE: [u16; 256] = crc15_table();

const fn crc15_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 7;
        let mut b = 0;
        while b < 8 {
            let top = crc >> 14 & 1 != 0;
            crc = (crc << 1) & 0x7FFF;
            if top {
                crc ^= CRC15_POLY;
            }
            b += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// The bit-serial CRC-15 register after the `width` low bits of `value`,
/// most significant first.
fn crc15_bits(mut crc: u16, value: u32, width: u32) -> u16 {
    for i in (0..width).rev() {
        let feedback = (value >> i & 1 != 0) ^ (crc >> 14 & 1 != 0);
        crc = (crc << 1) & 0x7FFF;
        if feedback {
            crc ^= CRC15_POLY;
        }
    }
    crc
}

fn crc15_byte(crc: u16, byte: u8) -> u16 {
    ((crc << 8) & 0x7FFF) ^ CRC15_TABLE[usize::from((crc >> 7) as u8 ^ byte)]
}

/// The CRC-15 the frame carries, over its unstuffed SOF..DATA bits.
#[inline]
pub fn crc15(frame: &RawFrame) -> u16 {
    let h = header(frame);
    // 19 header bits: three bit by bit, then two whole bytes.
    let mut crc = crc15_bits(0, h >> 16, 3);
    crc = crc15_byte(crc, (h >> 8) as u8);
    crc = crc15_byte(crc, h as u8);
    for &byte in &frame.data[..usize::from(data_len(frame))] {
        crc = crc15_byte(crc, byte);
    }
    crc
}

/// A transmitter's stuffing state after at least one bit: the last bit on
/// the wire and how many equal bits end there (1..=4; the fifth is
/// followed by a stuff bit, which starts a run of one).
#[derive(Clone, Copy)]
struct Stuffer {
    last: bool,
    run: u32,
}

impl Stuffer {
    /// Sends `bit`; returns whether a stuff bit follows it.
    const fn push(&mut self, bit: bool) -> bool {
        if bit == self.last {
            self.run += 1;
        } else {
            self.last = bit;
            self.run = 1;
        }
        if self.run == 5 {
            // The stuff bit is the complement and starts a new run.
            self.last = !bit;
            self.run = 1;
            return true;
        }
        false
    }

    /// 0..8: `last` and `run` in one index.
    const fn index(self) -> usize {
        (self.last as usize) << 2 | (self.run as usize - 1)
    }

    const fn of_index(i: usize) -> Stuffer {
        Stuffer {
            last: i >> 2 != 0,
            run: (i & 3) as u32 + 1,
        }
    }
}

/// Per stuffing state and byte sent (most significant bit first): the stuff
/// bits inserted, and the state after, as `stuffed << 4 | state`.
const STUFF_TABLE: [[u8; 256]; 8] = stuff_table();

const fn stuff_table() -> [[u8; 256]; 8] {
    let mut table = [[0u8; 256]; 8];
    let mut state = 0;
    while state < 8 {
        let mut byte = 0;
        while byte < 256 {
            let mut s = Stuffer::of_index(state);
            let mut stuffed = 0u8;
            let mut i = 8;
            while i > 0 {
                i -= 1;
                if s.push(byte >> i & 1 != 0) {
                    stuffed += 1;
                }
            }
            table[state][byte] = stuffed << 4 | s.index() as u8;
            byte += 1;
        }
        state += 1;
    }
    table
}

/// One byte through the stuffing state `state` by the table; returns the
/// stuff bits it took.
#[inline]
fn stuff_byte(state: &mut usize, byte: u8) -> u32 {
    let entry = STUFF_TABLE[*state][usize::from(byte)];
    *state = usize::from(entry & 0xF);
    u32::from(entry >> 4)
}

/// Stuff bits the transmitter inserts into SOF..CRC of this frame.
pub fn stuff_bits(frame: &RawFrame) -> u32 {
    let h = header(frame);
    // After the dominant SOF: two header bits alone, then everything up to
    // the CRC is whole bytes: two of the header, the data. Their stuffing
    // does not wait for the CRC, which the CPU computes alongside.
    let mut s = Stuffer {
        last: false,
        run: 1,
    };
    let mut stuffed = u32::from(s.push(h >> 17 & 1 != 0)) + u32::from(s.push(h >> 16 & 1 != 0));
    let mut state = s.index();
    stuffed += stuff_byte(&mut state, (h >> 8) as u8);
    stuffed += stuff_byte(&mut state, h as u8);
    for &byte in &frame.data[..usize::from(data_len(frame))] {
        stuffed += stuff_byte(&mut state, byte);
    }
    // The 15 CRC bits: a byte, then seven alone.
    let crc = crc15(frame);
    stuffed += stuff_byte(&mut state, (crc >> 7) as u8);
    let mut s = Stuffer::of_index(state);
    for i in (0..7).rev() {
        stuffed += u32::from(s.push(crc >> i & 1 != 0));
    }
    stuffed
}

/// Bits of a frame with `len` data bytes before stuffing, IFS included.
pub const fn unstuffed_frame_bits(len: u8) -> u32 {
    let len = if len > 8 { 8 } else { len } as u32;
    HEADER_BITS + 8 * len + CRC_BITS + TRAILER_BITS
}

/// Exact bits this frame occupies on the bus: its own stuffing, its own
/// CRC-15, and the 3-bit intermission before the next frame.
pub fn frame_bits(frame: &RawFrame) -> u32 {
    unstuffed_frame_bits(data_len(frame)) + stuff_bits(frame)
}

/// Upper bound over all frames with `len` data bytes: one stuff bit per four
/// bits after the first five of the stuffed region.
pub const fn worst_case_frame_bits(len: u8) -> u32 {
    let len = if len > 8 { 8 } else { len } as u32;
    let stuffed_region = HEADER_BITS + 8 * len + CRC_BITS;
    unstuffed_frame_bits(len as u8) + (stuffed_region - 1) / 4
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unstuffed SOF..DATA bits, one at a time: the definition the
    /// table-driven code above must equal.
    fn for_each_unstuffed_bit(frame: &RawFrame, mut visit: impl FnMut(bool)) {
        let mut field = |value: u32, width: u32| {
            for i in (0..width).rev() {
                visit(value >> i & 1 != 0);
            }
        };
        field(0, 1); // SOF, dominant
        field(u32::from(frame.id & 0x7FF), 11);
        field(0, 3); // RTR (data frame), IDE (base format), r0
        let len = data_len(frame);
        field(u32::from(len), 4);
        for &byte in &frame.data[..usize::from(len)] {
            field(u32::from(byte), 8);
        }
    }

    fn crc15_bit_serial(frame: &RawFrame) -> u16 {
        let mut crc: u16 = 0;
        for_each_unstuffed_bit(frame, |bit| crc = crc15_bits(crc, u32::from(bit), 1));
        crc
    }

    /// Stuffing bit by bit, from the state before SOF (no bit yet).
    fn stuff_bits_bit_serial(frame: &RawFrame) -> u32 {
        let mut last = false;
        let mut run = 0;
        let mut stuffed = 0;
        let mut push = |bit: bool| {
            if run > 0 && bit == last {
                run += 1;
            } else {
                last = bit;
                run = 1;
            }
            if run == 5 {
                stuffed += 1;
                last = !bit;
                run = 1;
            }
        };
        for_each_unstuffed_bit(frame, &mut push);
        let crc = crc15_bit_serial(frame);
        for i in (0..CRC_BITS).rev() {
            push(crc >> i & 1 != 0);
        }
        stuffed
    }

    #[test]
    fn the_tables_equal_the_bit_serial_definitions() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut frames = Vec::new();
        for id in 0..=0x7FFu16 {
            for len in [0u8, 1, 8] {
                frames.push(RawFrame {
                    id,
                    len,
                    data: next().to_le_bytes(),
                });
            }
        }
        for _ in 0..20_000 {
            let r = next();
            // Long runs of equal bits too: all-zero and all-one payloads.
            let data = match r % 4 {
                0 => [0; 8],
                1 => [0xFF; 8],
                _ => next().to_le_bytes(),
            };
            frames.push(RawFrame {
                id: (r >> 8) as u16 & 0x7FF,
                len: (r >> 20) as u8 % 10, // a corrupt len above 8 sends 8
                data,
            });
        }
        for f in &frames {
            assert_eq!(crc15(f), crc15_bit_serial(f), "{f:?}");
            assert_eq!(stuff_bits(f), stuff_bits_bit_serial(f), "{f:?}");
        }
    }

    #[test]
    fn all_dominant_frame_by_hand() {
        // id 0, DLC 0: SOF..DLC are 19 zeros and the CRC of zeros is zero,
        // so 34 zeros: a stuff bit after zeros 5, 10, 15, 20, 25, 30 = 6.
        let f = RawFrame::new(0x000, &[]).unwrap();
        assert_eq!(crc15(&f), 0);
        assert_eq!(stuff_bits(&f), 6);
        assert_eq!(frame_bits(&f), 34 + 6 + 13);
    }

    #[test]
    fn one_data_byte_frame_by_hand() {
        // id 0, DLC 1, data 00: the message is 18 zeros, a one, 8 zeros, so
        // CRC = x^23 mod G. From x^15 mod G = 0x4599, eight times "shift,
        // xor 0xC599 if bit 15": 4EAB 58CF 7407 2D97 5B2E 73C5 2213 4426.
        let f = RawFrame::new(0x000, &[0x00]).unwrap();
        assert_eq!(crc15(&f), 0x4426);
        // Stuffed stream: 0x5 s 0x5 s 0x5 s 000 1 0x5 s 000 | CRC
        // 100010000100110 has no run of five: 4 stuff bits.
        assert_eq!(stuff_bits(&f), 4);
        assert_eq!(frame_bits(&f), 19 + 8 + 15 + 13 + 4);
    }

    #[test]
    fn bounds() {
        assert_eq!(unstuffed_frame_bits(8), 111);
        assert_eq!(worst_case_frame_bits(8), 135);
        assert_eq!(worst_case_frame_bits(0), 55);
        assert_eq!(worst_case_frame_bits(200), 135);
    }
}
