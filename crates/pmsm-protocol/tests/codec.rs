//! Round trips, totality of decoding, and the typed errors.

mod common;

use common::*;
use pmsm_protocol::{
    can_id, check_sequence, frame_bits, worst_case_frame_bits, Command, DecodeError, Frame,
    Function, LoadCommand, LoadInstant, NodeId, RawFrame, SequenceTracker, FRAME_LEN,
};
use proptest::prelude::*;

fn raw_frame() -> impl Strategy<Value = RawFrame> {
    (any::<u16>(), any::<u8>(), any::<[u8; 8]>()).prop_map(|(id, len, data)| RawFrame {
        id,
        len,
        data,
    })
}

/// A raw frame whose id is one of ours, so decoding gets past the id check.
fn raw_frame_with_known_id() -> impl Strategy<Value = RawFrame> {
    (
        proptest::sample::select(Function::ALL.to_vec()),
        node(),
        prop_oneof![Just(8u8), 0u8..=15],
        any::<[u8; 8]>(),
    )
        .prop_map(|(function, node, len, data)| RawFrame {
            id: can_id(function, node),
            len,
            data,
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn every_frame_round_trips(frame in frame(), node in node()) {
        let raw = frame.encode(node);
        prop_assert_eq!(raw.len, FRAME_LEN);
        prop_assert_eq!(raw.id >> 4, frame.function().code() as u16);
        prop_assert_eq!(Frame::decode(&raw), Ok((node, frame)));
    }

    #[test]
    fn decode_is_total(raw in raw_frame()) {
        // Any result is fine; a panic fails the test. A success re-encodes
        // to the same bytes: decoding accepts exactly one spelling.
        if let Ok((node, frame)) = Frame::decode(&raw) {
            prop_assert_eq!(frame.encode(node), raw);
        }
    }

    #[test]
    fn decode_of_known_ids_is_total_and_canonical(raw in raw_frame_with_known_id()) {
        match Frame::decode(&raw) {
            Ok((node, frame)) => prop_assert_eq!(frame.encode(node), raw),
            Err(DecodeError::WrongLength { expected, got }) => {
                prop_assert_eq!(expected, 8);
                prop_assert_ne!(got, 8);
                prop_assert_eq!(got, raw.len);
            }
            Err(DecodeError::UnknownId(_)) => prop_assert!(false, "id is known"),
            Err(_) => prop_assert_eq!(raw.len, 8),
        }
    }

    #[test]
    fn wrong_length_is_typed(frame in frame(), node in node(), len in 0u8..=255) {
        prop_assume!(len != 8);
        let mut raw = frame.encode(node);
        raw.len = len;
        prop_assert_eq!(Frame::decode(&raw), Err(DecodeError::WrongLength { expected: 8, got: len }));
    }

    #[test]
    fn unknown_ids_are_typed(frame in frame(), id in any::<u16>()) {
        prop_assume!(Function::of_id(id).is_none());
        let mut raw = frame.encode(NodeId::new(1).unwrap());
        raw.id = id;
        prop_assert_eq!(Frame::decode(&raw), Err(DecodeError::UnknownId(id)));
    }

    #[test]
    fn any_single_bit_flip_in_a_command_is_caught(command in command(), bit in 0usize..64) {
        let mut raw = Frame::Command(command).encode(NodeId::new(3).unwrap());
        raw.data[bit / 8] ^= 1 << (bit % 8);
        // CRC-16 detects every single-bit error.
        let decoded = Frame::decode(&raw);
        prop_assert!(matches!(decoded, Err(DecodeError::BadCrc { .. })), "{:?}", decoded);
    }

    #[test]
    fn any_single_bit_flip_in_a_load_command_is_caught(m in load_command(), bit in 0usize..64) {
        let mut raw = Frame::LoadCommand(m).encode(NodeId::new(3).unwrap());
        raw.data[bit / 8] ^= 1 << (bit % 8);
        let decoded = Frame::decode(&raw);
        prop_assert!(matches!(decoded, Err(DecodeError::BadCrc { .. })), "{:?}", decoded);
    }

    #[test]
    fn any_one_or_two_bit_flips_in_a_sealed_frame_are_caught(
        status in drive_status(),
        hb in heartbeat(),
        a in 0usize..64,
        b in 0usize..64,
    ) {
        // Hamming distance 4 of CRC-16/CCITT-FALSE at this length: every
        // error of up to 3 bits is detected; here 1 and 2.
        for frame in [Frame::DriveStatus(status), Frame::Heartbeat(hb)] {
            let mut raw = frame.encode(NodeId::new(2).unwrap());
            raw.data[a / 8] ^= 1 << (a % 8);
            if b != a {
                raw.data[b / 8] ^= 1 << (b % 8);
            }
            let decoded = Frame::decode(&raw);
            prop_assert!(matches!(decoded, Err(DecodeError::BadCrc { .. })), "{:?}", decoded);
        }
    }

    #[test]
    fn a_sealed_payload_is_not_valid_under_another_id(command in command(), other in 2u8..=15) {
        // The CRC covers the id: a Command of drive 1 replayed on drive
        // `other`'s id fails.
        let mut raw = Frame::Command(command).encode(NodeId::new(1).unwrap());
        raw.id = can_id(Function::Command, NodeId::new(other).unwrap());
        let decoded = Frame::decode(&raw);
        prop_assert!(matches!(decoded, Err(DecodeError::BadCrc { .. })), "{:?}", decoded);
    }

    #[test]
    fn stuffed_bits_lie_between_the_bounds(raw in raw_frame()) {
        let len = raw.len.min(8);
        let bits = frame_bits(&raw);
        prop_assert!(bits >= 47 + 8 * u32::from(len));
        prop_assert!(bits <= worst_case_frame_bits(len));
    }

    #[test]
    fn sequence_lost_count_is_forward_distance(expected in any::<u8>(), lost in 1u8..=255) {
        let got = expected.wrapping_add(lost);
        let e = check_sequence(expected, got).unwrap_err();
        prop_assert_eq!((e.expected, e.got, e.lost()), (expected, got, lost));
        prop_assert_eq!(check_sequence(expected, expected), Ok(()));
    }

    #[test]
    fn tracker_totals_lost_frames(start in any::<u8>(), steps in proptest::collection::vec(1u8..=20, 1..200)) {
        let mut tracker = SequenceTracker::new();
        let mut seq = start;
        tracker.observe(seq).unwrap();
        let mut lost = 0u64;
        let mut gaps = 0u64;
        for step in steps {
            seq = seq.wrapping_add(step);
            let result = tracker.observe(seq);
            if step == 1 {
                prop_assert!(result.is_ok());
            } else {
                prop_assert_eq!(result.unwrap_err().lost(), step - 1);
                lost += u64::from(step - 1);
                gaps += 1;
            }
        }
        prop_assert_eq!((tracker.lost(), tracker.gaps()), (lost, gaps));
    }
}

fn sealed(id: u16, mut data: [u8; 8]) -> RawFrame {
    let crc = pmsm_protocol::crc16(id, &data[..6]);
    data[6..8].copy_from_slice(&crc.to_le_bytes());
    RawFrame { id, len: 8, data }
}

#[test]
fn reserved_bits_are_rejected_even_with_a_good_crc() {
    // Command byte 0 bit 5 (bit 4 is the fault reset), and byte 4, each
    // reserved.
    for data in [[0x20, 0, 0, 0, 0, 0, 0, 0], [0x09, 1, 0, 0, 0x80, 0, 0, 0]] {
        assert_eq!(
            Frame::decode(&sealed(0x011, data)),
            Err(DecodeError::ReservedBitsSet)
        );
    }
    // Feedback bits 22..=23 of the angle word.
    let feedback = RawFrame {
        id: 0x021,
        len: 8,
        data: [0, 0, 0, 0, 0, 0, 0x40, 0],
    };
    assert_eq!(Frame::decode(&feedback), Err(DecodeError::ReservedBitsSet));
    // DriveStatus fault bit 6 (bit 5 is over-speed, bit 7 the state),
    // Heartbeat fault bits 6 and 7 of byte 5.
    for (id, data) in [
        (0x051, [0, 0, 0x40, 0, 0, 0, 0, 0]),
        (0x701, [5, 0, 0, 0, 0, 0x40, 0, 0]),
        (0x701, [5, 0, 0, 0, 0, 0x80, 0, 0]),
    ] {
        assert_eq!(
            Frame::decode(&sealed(id, data)),
            Err(DecodeError::ReservedBitsSet)
        );
    }
}

#[test]
fn undefined_enumerations_are_out_of_range() {
    let cases = [
        (0x041, [0, 0, 0, 0, 4, 0, 0, 0], "LoadFeedback.state", 4),
        (0x700, [0x06, 0, 0, 0, 0, 0, 0, 0], "Heartbeat.state", 6),
    ];
    for (id, data, field, value) in cases {
        assert_eq!(
            Frame::decode(&sealed(id, data)),
            Err(DecodeError::OutOfRange { field, value })
        );
    }
}

#[test]
fn bad_crc_reports_both_values() {
    let mut raw = Frame::Command(Command::safe(0)).encode(NodeId::new(1).unwrap());
    let good = u16::from_le_bytes([raw.data[6], raw.data[7]]);
    raw.data[7] ^= 0xFF;
    assert_eq!(
        Frame::decode(&raw),
        Err(DecodeError::BadCrc {
            computed: good,
            received: good ^ 0xFF00
        })
    );
}

#[test]
fn command_wire_bytes_by_hand() {
    // V5 enabled, sequence 0x2A: byte 0 = 0b1101. The CRC-16/CCITT-FALSE
    // of the id (11 00) and 0D 2A 00 00 00 00 is 0x4B00 (bitwise, in
    // scripts/pmsm_can.py), stored little-endian.
    let raw = Frame::Command(Command::new(pmsm_core::VoltageVector::V5, true, 0x2A))
        .encode(NodeId::new(1).unwrap());
    assert_eq!(raw.id, 0x011);
    assert_eq!(raw.len, 8);
    assert_eq!(raw.data, [0x0D, 0x2A, 0, 0, 0, 0, 0x00, 0x4B]);
}

#[test]
fn load_command_instant_wire_bytes_by_hand() {
    // 2 N m (2000 = 0x07D0), a step, sequence 5, enabled, 18.5 us into the
    // period: 37 steps of 500 ns in byte 5 bits 1..=7, so byte 5 = 1 | 37 << 1
    // = 0x4B. CRC-16/CCITT-FALSE of the id (31 00) and D0 07 00 00 05 4B is
    // 0xF50B (bitwise, in scripts/pmsm_can.py), stored little-endian.
    let instant = LoadInstant::from_ns(18_500).unwrap();
    assert_eq!(instant.raw(), 37);
    let m = LoadCommand::new(2.0, 0, true, 5).at_instant(instant);
    let raw = Frame::LoadCommand(m).encode(NodeId::new(1).unwrap());
    assert_eq!(raw.id, 0x031);
    assert_eq!(raw.data, [0xD0, 0x07, 0, 0, 0x05, 0x4B, 0x0B, 0xF5]);
    assert_eq!(
        Frame::decode(&raw),
        Ok((NodeId::new(1).unwrap(), Frame::LoadCommand(m)))
    );
    assert_eq!(m.instant.ns(), 18_500);
}

#[test]
fn load_command_instants_beyond_the_period_are_refused_even_with_a_good_crc() {
    for raw_instant in (LoadInstant::MAX_RAW + 1)..=127 {
        for enable in [0u8, 1] {
            let byte5 = enable | raw_instant << 1;
            assert_eq!(
                Frame::decode(&sealed(0x031, [0xD0, 0x07, 0, 0, 0, byte5, 0, 0])),
                Err(DecodeError::OutOfRange {
                    field: "LoadCommand.instant",
                    value: raw_instant
                }),
                "raw instant {raw_instant}"
            );
        }
    }
    // The last step inside the period decodes.
    let last = sealed(0x031, [0, 0, 0, 0, 0, LoadInstant::MAX_RAW << 1, 0, 0]);
    let Ok((_, Frame::LoadCommand(m))) = Frame::decode(&last) else {
        panic!("the 49.5 us instant must decode");
    };
    assert_eq!(m.instant.ns(), 49_500);
}
