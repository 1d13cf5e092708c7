//! Byte-level helpers shared by the message layouts: little-endian fields,
//! the CRC-16 integrity field over id and payload (every frame a receiver
//! acts on), and the CRC-8 of the former layout (kept for its check value).

use crc::{Crc, CRC_16_IBM_3740, CRC_8_SAE_J1850};

use crate::DecodeError;

/// Every frame of the protocol carries 8 data bytes.
pub const FRAME_LEN: u8 = 8;

/// CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF, not reflected; the
/// AUTOSAR E2E profile 1 CRC): check value 0x4B over "123456789".
const CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// The integrity byte of a frame: CRC-8 over its first seven bytes.
pub fn crc8(first_seven: &[u8]) -> u8 {
    CRC8.checksum(first_seven)
}

/// CRC-16/CCITT-FALSE (CRC-16/IBM-3740: poly 0x1021, init 0xFFFF, not
/// reflected, xorout 0): check value 0x29B1 over "123456789". Hamming
/// distance 4 up to 32 767 bits; a random frame passes it 1 time in 65 536.
const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// The integrity field of a frame: CRC-16/CCITT-FALSE over its 11-bit id
/// (two bytes, little-endian) and its data bytes 0..=5. The id is covered
/// so that a payload valid for one frame is not valid for another (another
/// node's, or another function's).
pub fn crc16(id: u16, first_six: &[u8]) -> u16 {
    match <&[u8; 6]>::try_from(first_six) {
        Ok(six) => crc16_of_frame(id, six),
        Err(_) => crc16_bytewise(id, first_six),
    }
}

/// [`crc16`] byte by byte through the `crc` crate, for any length.
fn crc16_bytewise(id: u16, bytes: &[u8]) -> u16 {
    let mut digest = CRC16.digest();
    digest.update(&id.to_le_bytes());
    digest.update(bytes);
    digest.finalize()
}

/// `CRC16_SLICES[k][b]`: what byte `b` followed by `k` zero bytes adds to
/// a CRC-16/CCITT-FALSE register (poly 0x1021, not reflected) that
/// starts at 0. A CRC is linear, so the CRC of 8 bytes is the XOR of one
/// lookup per byte (slice-by-8), the register's start value folded into
/// the first two bytes.
const CRC16_SLICES: [[u16; 256]; 8] = crc16_slices();

const fn crc16_slices() -> [[u16; 256]; 8] {
    let mut t = [[0u16; 256]; 8];
    let mut b = 0;
    while b < 256 {
        let mut r = (b as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            r = if r & 0x8000 != 0 {
                (r << 1) ^ 0x1021
            } else {
                r << 1
            };
            bit += 1;
        }
        t[0][b] = r;
        b += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut b = 0;
        while b < 256 {
            let r = t[k - 1][b];
            t[k][b] = (r << 8) ^ t[0][(r >> 8) as usize];
            b += 1;
        }
        k += 1;
    }
    t
}

/// The frame's CRC-16 over its id and bytes 0..=5: eight independent
/// lookups instead of a chain of eight (it is computed for every Command
/// sent and received, every period).
#[inline]
fn crc16_of_frame(id: u16, six: &[u8; 6]) -> u16 {
    const INIT: u16 = 0xFFFF;
    let [id_lo, id_hi] = id.to_le_bytes();
    let t = &CRC16_SLICES;
    t[7][usize::from(id_lo ^ (INIT >> 8) as u8)]
        ^ t[6][usize::from(id_hi ^ INIT as u8)]
        ^ t[5][usize::from(six[0])]
        ^ t[4][usize::from(six[1])]
        ^ t[3][usize::from(six[2])]
        ^ t[2][usize::from(six[3])]
        ^ t[1][usize::from(six[4])]
        ^ t[0][usize::from(six[5])]
}

/// Check bytes 6..=7 (LE) against the CRC-16 of `id` and bytes 0..=5.
#[inline]
pub fn check_crc(id: u16, data: &[u8; 8]) -> Result<(), DecodeError> {
    let computed = crc16_of_frame(id, first_six(data));
    let received = get_u16(data, 6);
    if computed == received {
        Ok(())
    } else {
        Err(DecodeError::BadCrc { computed, received })
    }
}

/// Write the integrity field into bytes 6..=7.
#[inline]
pub fn seal(id: u16, data: &mut [u8; 8]) {
    let crc = crc16_of_frame(id, first_six(data));
    put_u16(data, 6, crc);
}

/// Bytes 0..=5 of a frame, the ones its CRC covers with its id.
fn first_six(data: &[u8; 8]) -> &[u8; 6] {
    let [six @ .., _, _] = data;
    six
}

#[inline]
pub fn get_u16(data: &[u8; 8], at: usize) -> u16 {
    u16::from_le_bytes([data[at], data[at + 1]])
}

#[inline]
pub fn get_i16(data: &[u8; 8], at: usize) -> i16 {
    i16::from_le_bytes([data[at], data[at + 1]])
}

#[inline]
pub fn put_u16(data: &mut [u8; 8], at: usize, value: u16) {
    data[at..at + 2].copy_from_slice(&value.to_le_bytes());
}

#[inline]
pub fn put_i16(data: &mut [u8; 8], at: usize, value: i16) {
    data[at..at + 2].copy_from_slice(&value.to_le_bytes());
}

/// `Err(ReservedBitsSet)` if any of `bits` is set in `value`.
#[inline]
pub fn reserved_zero(value: u32, bits: u32) -> Result<(), DecodeError> {
    if value & bits == 0 {
        Ok(())
    } else {
        Err(DecodeError::ReservedBitsSet)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_sae_j1850_check_value() {
        assert_eq!(crc8(b"123456789"), 0x4B);
    }

    #[test]
    fn crc16_ccitt_false_check_value() {
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
    }

    /// The frame CRC by its slice tables is the crc crate's (its check
    /// value is tested above), for every id and a spread of payloads.
    #[test]
    fn the_sliced_crc16_equals_the_crc_crate() {
        let reference = crc16_bytewise;
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for id in 0..=crate::MAX_STANDARD_ID {
            for _ in 0..16 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let bytes = x.to_le_bytes();
                let six: [u8; 6] = [bytes[0], bytes[1], bytes[2], bytes[3], bytes[4], bytes[5]];
                assert_eq!(crc16_of_frame(id, &six), reference(id, &six));
                assert_eq!(crc16(id, &six), reference(id, &six));
            }
        }
        for b in 0..=255u8 {
            let six = [b; 6];
            assert_eq!(crc16_of_frame(0x7FF, &six), reference(0x7FF, &six));
        }
        assert_eq!(crc16(0x011, &[1, 2, 3]), reference(0x011, &[1, 2, 3]));
    }

    #[test]
    fn seal_then_check_covers_the_id() {
        let mut data = [1, 2, 3, 4, 5, 6, 0, 0];
        seal(0x011, &mut data);
        assert_eq!(check_crc(0x011, &data), Ok(()));
        assert!(matches!(
            check_crc(0x012, &data),
            Err(DecodeError::BadCrc { .. })
        ));
        data[3] ^= 0x10;
        assert!(matches!(
            check_crc(0x011, &data),
            Err(DecodeError::BadCrc { .. })
        ));
    }
}
