//! scripts/decode_candump.py on a candump log of one simulated exchange.

mod python;

use pmsm_core::{SensorSample, VoltageVector};
use pmsm_protocol::{
    Command, DriveState, DriveStatus, Feedback, Frame, Heartbeat, LoadCommand, LoadFeedback,
    LoadState, NodeId, NodeState, RawFrame,
};

const PERIODS: u32 = 2000;

fn candump_line(t_s: f64, raw: &RawFrame) -> String {
    let hex: String = raw.payload().iter().map(|b| format!("{b:02X}")).collect();
    format!("({t_s:.6}) vcan0 {:03X}#{hex}\n", raw.id)
}

/// What the bus of drive 1 carries for `PERIODS` periods: Command k and
/// Feedback k each period, status every 20 ms, load frames, heartbeats.
fn exchange_log() -> String {
    let drive = NodeId::new(1).unwrap();
    let mut log = String::new();
    for k in 0..PERIODS {
        let t = f64::from(k) * 50e-6;
        let seq = (k % 256) as u8;
        let vector = VoltageVector::active_wrapping(k as i32 / 7);
        let command = Command::new(vector, k > 10, seq);
        log += &candump_line(t, &Frame::from(command).encode(drive));
        let sample = SensorSample {
            i_a_a: 3.0 * (f64::from(k) * 0.01).sin(),
            i_b_a: 3.0 * (f64::from(k) * 0.01 - 2.1).sin(),
            theta_m_rad: (f64::from(k) * 0.005) % std::f64::consts::TAU,
            dc_bus_v: 311.0,
        };
        let feedback =
            Feedback::from_sample(&sample, command.effective_vector(), k > 10, false, seq);
        log += &candump_line(t + 20e-6, &Frame::from(feedback).encode(drive));
        if k % 400 == 0 {
            let mut status = DriveStatus {
                state: DriveState::Enabled,
                ..DriveStatus::default()
            };
            status.set_dc_bus_v(311.0);
            log += &candump_line(t + 30e-6, &Frame::from(status).encode(drive));
            let hb = Heartbeat {
                state: NodeState::Operational,
                counter: (k / 400) as u16,
                run_id: 0x2A17,
                faults: pmsm_protocol::FaultFlags::NONE,
            };
            log += &candump_line(t + 35e-6, &Frame::from(hb).encode(NodeId::CONTROLLER));
            log += &candump_line(t + 40e-6, &Frame::from(hb).encode(drive));
        }
        if k % 20 == 0 {
            let target = if k < 1000 { 0.0 } else { 2.0 };
            let load = LoadFeedback {
                torque_measured_raw: pmsm_core::scaling::torque_to_raw(target * 0.99),
                torque_target_raw: pmsm_core::scaling::torque_to_raw(target),
                state: LoadState::Holding,
                sequence: u8::from(k >= 1000),
            };
            log += &candump_line(t + 45e-6, &Frame::from(load).encode(drive));
        }
        if k == 1000 {
            let cmd = LoadCommand::new(2.0, 0, true, 1);
            log += &candump_line(t + 42e-6, &Frame::from(cmd).encode(drive));
        }
    }
    log
}

fn run_on(name: &str, log: &str) -> std::process::Output {
    let dir = python::temp_dir(name);
    let path = dir.join("candump.log");
    std::fs::write(&path, log).unwrap();
    let output = python::run_script("decode_candump.py", &path);
    std::fs::remove_dir_all(&dir).ok();
    output
}

#[test]
fn clean_log_decodes_with_a_summary() {
    let output = run_on("candump-clean", &exchange_log());
    assert!(output.status.success(), "{}", python::describe(&output));
    let stdout = String::from_utf8_lossy(&output.stdout);
    for line in [
        format!("Command_N1: {PERIODS} frames, nodes 1, sequence gaps 0"),
        format!("Feedback_N1: {PERIODS} frames, nodes 1, sequence gaps 0"),
        "DriveStatus_N1: 5 frames".to_string(),
        "Heartbeat_Controller: 5 frames, nodes 0".to_string(),
        "LoadCommand_N1: 1 frames".to_string(),
        "  TorqueTarget: 0 .. 2".to_string(),
    ] {
        assert!(stdout.contains(&line), "missing {line:?} in\n{stdout}");
    }
}

#[test]
fn bad_frames_fail_the_decode() {
    let clean = exchange_log();
    let first_command = clean.lines().next().unwrap().to_string();
    // Last hex digit of the line is the CRC's low nibble: change it.
    let mut bad_crc = first_command.clone();
    let last = bad_crc.pop().unwrap();
    bad_crc.push(if last == '0' { '1' } else { '0' });
    let cases = [
        (bad_crc, "bad CRC"),
        ("(0.5) vcan0 123#0000000000000000".to_string(), "unknown id"),
        ("(0.5) vcan0 021#00000000".to_string(), "length 4"),
        (
            "(0.5) vcan0 021#000000000000C000".to_string(),
            "reserved signal Reserved",
        ),
    ];
    for (i, (line, why)) in cases.into_iter().enumerate() {
        let log = format!("{clean}{line}\n");
        let output = run_on(&format!("candump-bad{i}"), &log);
        assert_eq!(
            output.status.code(),
            Some(1),
            "{line}: {}",
            python::describe(&output)
        );
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(
            stdout.contains(why),
            "{line}: expected {why:?} in\n{stdout}"
        );
        assert!(stdout.contains("1 bad"), "{stdout}");
    }
}
