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
    let mut digest = CRC16.digest();
    digest.update(&id.to_le_bytes());
    digest.update(first_six);
    digest.finalize()
}

/// Check bytes 6..=7 (LE) against the CRC-16 of `id` and bytes 0..=5.
pub fn check_crc(id: u16, data: &[u8; 8]) -> Result<(), DecodeError> {
    let computed = crc16(id, &data[..6]);
    let received = get_u16(data, 6);
    if computed == received {
        Ok(())
    } else {
        Err(DecodeError::BadCrc { computed, received })
    }
}

/// Write the integrity field into bytes 6..=7.
pub fn seal(id: u16, data: &mut [u8; 8]) {
    let crc = crc16(id, &data[..6]);
    put_u16(data, 6, crc);
}

pub fn get_u16(data: &[u8; 8], at: usize) -> u16 {
    u16::from_le_bytes([data[at], data[at + 1]])
}

pub fn get_i16(data: &[u8; 8], at: usize) -> i16 {
    i16::from_le_bytes([data[at], data[at + 1]])
}

pub fn put_u16(data: &mut [u8; 8], at: usize, value: u16) {
    data[at..at + 2].copy_from_slice(&value.to_le_bytes());
}

pub fn put_i16(data: &mut [u8; 8], at: usize, value: i16) {
    data[at..at + 2].copy_from_slice(&value.to_le_bytes());
}

/// `Err(ReservedBitsSet)` if any of `bits` is set in `value`.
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
