//! Decoding frames that get past the CRC: random payloads sealed with a
//! correct CRC-8 on every id of the protocol. A random frame passes the CRC
//! once in 256, so `codec.rs`'s random frames rarely test what lies behind
//! it; here every case does.

use pmsm_protocol::{can_id, crc8, DecodeError, Frame, Function, NodeId, RawFrame};
use proptest::prelude::*;

fn sealed_frame() -> impl Strategy<Value = RawFrame> {
    (
        proptest::sample::select(Function::ALL.to_vec()),
        0u8..=NodeId::MAX,
        any::<[u8; 7]>(),
        // Bytes 0..=6 with few bits set reach the valid layouts (reserved
        // bits zero) often.
        any::<[u8; 7]>(),
    )
        .prop_map(|(function, node, bytes, mask)| {
            let mut data = [0u8; 8];
            for i in 0..7 {
                data[i] = bytes[i] & mask[i] & [0x0F, 0xFF, 0x01, 0x03, 0xFF, 0x01, 0x00][i]
                    | bytes[i] & !mask[i] & mask[(i + 1) % 7];
            }
            data[7] = crc8(&data[..7]);
            RawFrame {
                id: can_id(function, NodeId::new(node).expect("0..=15")),
                len: 8,
                data,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    #[test]
    fn sealed_frames_decode_canonically_or_give_a_field_error(raw in sealed_frame()) {
        match Frame::decode(&raw) {
            Ok((node, frame)) => {
                prop_assert_eq!(node.get(), (raw.id & 0x0F) as u8);
                prop_assert_eq!(frame.encode(node), raw);
            }
            // The CRC is right and the id and length are ours: what is left
            // to refuse is a field.
            Err(e) => prop_assert!(
                matches!(
                    e,
                    DecodeError::ReservedBitsSet
                        | DecodeError::OutOfRange { .. }
                        | DecodeError::BadVector(_)
                ),
                "{:?}: {:?}", raw, e
            ),
        }
    }
}
