//! The DBC against a third-party decoder: frames encoded by our codec must
//! decode in cantools to the physical values our codec meant, and encode
//! back to the same bytes.

mod common;
mod python;

use pmsm_core::scaling::{current_from_raw, ENCODER_COUNTS_PER_REV};
use pmsm_core::VoltageVector;
use pmsm_protocol::{
    Command, DriveState, DriveStatus, FaultFlags, Feedback, Frame, Heartbeat, LoadCommand,
    LoadFeedback, LoadInstant, LoadState, NodeId, NodeState, RawFrame,
};
use proptest::strategy::{Strategy, ValueTree};
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use serde_json::{json, Map, Value};

/// The DBC signals a frame should decode to, physical values from our accessors.
fn expected_signals(frame: &Frame, raw: &RawFrame) -> Map<String, Value> {
    let flag = |b: bool| json!(u8::from(b));
    let crc = json!(u16::from_le_bytes([raw.data[6], raw.data[7]]));
    let value = match frame {
        Frame::Command(c) => json!({
            "Vector": c.vector.index(), "Enable": flag(c.enable),
            "FaultReset": flag(c.fault_reset), "Reserved0": 0,
            "Sequence": c.sequence, "Reserved1": 0, "Crc": crc,
        }),
        Frame::Feedback(f) => json!({
            "IA": f.i_a_a(), "IB": f.i_b_a(), "ThetaM": f.theta_m_rad(),
            "LatchedVector": f.latched_vector.index(), "Enabled": flag(f.enabled),
            "Fault": flag(f.fault), "Reserved": 0, "Sequence": f.sequence,
        }),
        Frame::LoadCommand(l) => json!({
            "TorqueTarget": l.torque_target_nm(), "RiseTime": l.rise_time_ms,
            "Sequence": l.sequence, "Enable": flag(l.enable), "Instant": l.instant.ns(),
            "Crc": crc,
        }),
        Frame::LoadFeedback(l) => json!({
            "TorqueMeasured": l.torque_measured_nm(), "TorqueTarget": l.torque_target_nm(),
            "State": l.state as u8, "Sequence": l.sequence, "Crc": crc,
        }),
        Frame::DriveStatus(s) => json!({
            "DcBus": s.dc_bus_v(),
            "FaultOverCurrent": flag(s.faults.contains(FaultFlags::OVER_CURRENT)),
            "FaultWatchdog": flag(s.faults.contains(FaultFlags::WATCHDOG)),
            "FaultBadFrame": flag(s.faults.contains(FaultFlags::BAD_FRAME)),
            "FaultSequenceGap": flag(s.faults.contains(FaultFlags::SEQUENCE_GAP)),
            "FaultDcBus": flag(s.faults.contains(FaultFlags::DC_BUS)),
            "FaultOverSpeed": flag(s.faults.contains(FaultFlags::OVER_SPEED)),
            "ReservedFaults": 0, "State": s.state as u8,
            "WatchdogTrips": s.watchdog_trips, "BadFrames": s.bad_frames,
            "Sequence": s.sequence, "Crc": crc,
        }),
        Frame::Heartbeat(h) => json!({
            "State": h.state as u8, "Counter": h.counter, "RunId": h.run_id,
            "Faults": h.faults.bits(),
            "Reserved": 0, "Crc": crc,
        }),
    };
    match value {
        Value::Object(map) => map,
        _ => unreachable!("json! of an object literal"),
    }
}

fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

/// Extremes of every field, on several nodes.
fn edge_frames() -> Vec<(NodeId, Frame)> {
    let mut frames = Vec::new();
    for v in VoltageVector::ALL {
        for (enable, seq) in [(false, 0u8), (true, 255)] {
            frames.push((node(1), Command::new(v, enable, seq).into()));
        }
    }
    let max_count = ENCODER_COUNTS_PER_REV - 1;
    for (i_a, i_b, angle, seq) in [
        (i16::MIN, i16::MAX, 0, 0u8),
        (i16::MAX, i16::MIN, max_count, 255),
        (0, -1, 1, 1),
        (-1234, 4321, ENCODER_COUNTS_PER_REV / 2, 128),
    ] {
        let feedback = Feedback {
            i_a_raw: i_a,
            i_b_raw: i_b,
            angle_counts: angle,
            latched_vector: VoltageVector::from_index(seq % 8).unwrap(),
            enabled: seq % 2 == 0,
            fault: seq > 127,
            sequence: seq,
        };
        assert_eq!(feedback.i_a_a(), current_from_raw(i_a));
        frames.push((node(1), feedback.into()));
    }
    for (torque, rise, enable, seq, instant) in [
        (i16::MIN, 0u16, false, 0u8, 0u8),
        (i16::MAX, u16::MAX, true, 255, LoadInstant::MAX_RAW),
        (2000, 5, true, 7, 37),
    ] {
        frames.push((
            node(1),
            LoadCommand {
                torque_target_raw: torque,
                rise_time_ms: rise,
                enable,
                sequence: seq,
                instant: LoadInstant::from_raw(instant).unwrap(),
            }
            .into(),
        ));
    }
    for state in [
        LoadState::Off,
        LoadState::Ramping,
        LoadState::Holding,
        LoadState::Fault,
    ] {
        frames.push((
            node(1),
            LoadFeedback {
                torque_measured_raw: i16::MIN,
                torque_target_raw: i16::MAX,
                state,
                sequence: state as u8 * 80,
            }
            .into(),
        ));
    }
    for (dc, faults, state) in [
        (0u16, FaultFlags::NONE, DriveState::Safe),
        (u16::MAX, FaultFlags::ALL, DriveState::Enabled),
        (
            3110,
            FaultFlags::WATCHDOG.union(FaultFlags::BAD_FRAME),
            DriveState::Safe,
        ),
    ] {
        frames.push((
            node(1),
            DriveStatus {
                dc_bus_raw: dc,
                faults,
                state,
                watchdog_trips: dc as u8,
                bad_frames: u8::MAX - dc as u8,
                sequence: (dc >> 8) as u8,
            }
            .into(),
        ));
    }
    for (n, state, counter, run_id) in [
        (0, NodeState::Operational, 0u16, 1u16),
        (1, NodeState::BootUp, u16::MAX, u16::MAX),
        (1, NodeState::Stopped, 1, 0),
        (1, NodeState::PreOperational, 0x1234, 0x5678),
    ] {
        frames.push((
            node(n),
            Heartbeat {
                state,
                counter,
                run_id,
                faults: FaultFlags::WATCHDOG,
            }
            .into(),
        ));
    }
    // Other nodes use the node-1 layouts (the DBC's documented convention).
    for n in [2, 7, 15] {
        frames.push((node(n), Command::new(VoltageVector::V4, true, n).into()));
        frames.push((
            node(n),
            Feedback {
                sequence: n,
                ..Feedback::default()
            }
            .into(),
        ));
    }
    frames
}

/// Random frames from the proptest strategies with a fixed seed.
fn random_frames(count: usize) -> Vec<(NodeId, Frame)> {
    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        TestRng::from_seed(RngAlgorithm::ChaCha, &[0x5A; 32]),
    );
    let strategy = (common::node(), common::frame());
    (0..count)
        .map(|_| strategy.new_tree(&mut runner).expect("strategy").current())
        .collect()
}

fn write_expectations(frames: &[(NodeId, Frame)], path: &std::path::Path) {
    let entries: Vec<Value> = frames
        .iter()
        .map(|(node, frame)| {
            let raw = frame.encode(*node);
            let hex: String = raw.payload().iter().map(|b| format!("{b:02x}")).collect();
            json!({ "id": raw.id, "data": hex, "signals": expected_signals(frame, &raw) })
        })
        .collect();
    std::fs::write(path, serde_json::to_string_pretty(&entries).unwrap()).unwrap();
}

#[test]
fn cantools_decodes_our_frames_to_our_values() {
    let mut frames = edge_frames();
    frames.extend(random_frames(600));
    let dir = python::temp_dir("dbc");
    let path = dir.join("expected.json");
    write_expectations(&frames, &path);
    let output = python::run_script("dbc_check.py", &path);
    assert!(
        output.status.success(),
        "dbc_check.py failed: {}",
        python::describe(&output)
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains(&format!("dbc_check: {} frames", frames.len())),
        "{stdout}"
    );
    assert!(stdout.contains(", 0 problems"), "{stdout}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn dbc_check_catches_a_wrong_value() {
    // The check must be able to fail: a current off by one LSB.
    let feedback = Feedback {
        i_a_raw: 1000,
        ..Feedback::default()
    };
    let frame = Frame::from(feedback);
    let raw = frame.encode(node(1));
    let mut signals = expected_signals(&frame, &raw);
    signals.insert("IA".into(), json!(1.001));
    let hex: String = raw.payload().iter().map(|b| format!("{b:02x}")).collect();
    let dir = python::temp_dir("dbc-wrong");
    let path = dir.join("expected.json");
    let entries = json!([{ "id": raw.id, "data": hex, "signals": signals }]);
    std::fs::write(&path, entries.to_string()).unwrap();
    let output = python::run_script("dbc_check.py", &path);
    assert_eq!(
        output.status.code(),
        Some(1),
        "{}",
        python::describe(&output)
    );
    assert!(String::from_utf8_lossy(&output.stdout).contains("Feedback_N1.IA"));
    std::fs::remove_dir_all(&dir).ok();
}
