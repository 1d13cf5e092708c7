//! Decoding frames that get past the CRC: random payloads sealed with a
//! correct CRC-16 (over id and bytes 0..=5) on every id of the protocol
//! (Feedback, which has none, with random bytes 6..=7). A random frame
//! passes the CRC once in 65 536, so `codec.rs`'s random frames rarely test
//! what lies behind it; here every case does.

use pmsm_protocol::{can_id, crc16, DecodeError, Frame, Function, NodeId, RawFrame};
use proptest::prelude::*;

fn sealed_frame() -> impl Strategy<Value = RawFrame> {
    (
        proptest::sample::select(Function::ALL.to_vec()),
        0u8..=NodeId::MAX,
        any::<[u8; 8]>(),
        // Bytes 0..=5 with few bits set reach the valid layouts (reserved
        // bits zero) often.
        any::<[u8; 6]>(),
    )
        .prop_map(|(function, node, bytes, mask)| {
            let id = can_id(function, NodeId::new(node).expect("0..=15"));
            let mut data = bytes;
            for i in 0..6 {
                data[i] = bytes[i] & mask[i] & [0x1F, 0xFF, 0x01, 0x03, 0xFF, 0x3F][i]
                    | bytes[i] & !mask[i] & mask[(i + 1) % 6];
            }
            if function != Function::Feedback {
                let crc = crc16(id, &data[..6]);
                data[6..8].copy_from_slice(&crc.to_le_bytes());
            }
            RawFrame { id, len: 8, data }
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
