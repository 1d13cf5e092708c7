//! The seed inputs in `seeds/<target>/`: real frames, requests and daemon
//! lines, made here from the crates' own encoders so that they stay what
//! the code sends. `cargo test` checks the checked-in seeds are current;
//! `PMSM_FUZZ_WRITE_SEEDS=1 cargo test` rewrites them. Every seed and every
//! corpus input also passes its target's check here, without libFuzzer.

use pmsm_api::{
    Action, BusStatus, ControllerKind, DumpSummary, DumpTrigger, ErrorCode, FaultInfo,
    FaultSnapshot, FaultStatus, Field, FieldStat, FlightRecorderStatus, FrameCounters, LatencyUs, LoopStatus,
    RecordFormat, RecordingSummary, Reply, ReplyBody, Request, RequestError, ServerMessage, Status,
    TelemetryWindow,
};
use pmsm_core::VoltageVector;
use pmsm_fuzz::emu::{check_emulator, FLAG_TICK};
use pmsm_fuzz::frames::{check_decode, raw_frame_from_bytes, raw_frame_to_bytes};
use pmsm_fuzz::json::{check_request, check_server_message};
use pmsm_protocol::{
    Command, DriveState, DriveStatus, FaultFlags, Feedback, Frame, Heartbeat, LoadCommand,
    LoadFeedback, LoadState, NodeId, NodeState, RawFrame,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn node(n: u8) -> NodeId {
    NodeId::new(n).expect("node in 0..=15")
}

/// One frame of each message kind as the controller and the drive send
/// them, and the frames a flood or a broken sender puts on the bus.
fn frame_seeds() -> Vec<(String, RawFrame)> {
    let drive = node(1);
    let frames: Vec<(&str, Frame, NodeId)> = vec![
        (
            "command-enabled",
            Command::new(VoltageVector::V3, true, 41).into(),
            drive,
        ),
        ("command-safe", Command::safe(255).into(), drive),
        (
            "command-fault-reset",
            Command::safe(7).with_fault_reset().into(),
            drive,
        ),
        (
            "feedback",
            Feedback {
                i_a_raw: -1234,
                i_b_raw: 2500,
                angle_counts: 98_765,
                latched_vector: VoltageVector::V3,
                enabled: true,
                fault: false,
                sequence: 41,
            }
            .into(),
            drive,
        ),
        (
            "load-command",
            LoadCommand::new(2.0, 10, true, 7).into(),
            drive,
        ),
        (
            "load-feedback",
            LoadFeedback {
                torque_measured_raw: 1990,
                torque_target_raw: 2000,
                state: LoadState::Ramping,
                sequence: 7,
            }
            .into(),
            drive,
        ),
        (
            "drive-status",
            DriveStatus {
                dc_bus_raw: 3110,
                faults: FaultFlags::WATCHDOG.union(FaultFlags::BAD_FRAME),
                state: DriveState::Safe,
                watchdog_trips: 1,
                bad_frames: 3,
                sequence: 9,
            }
            .into(),
            drive,
        ),
        (
            "heartbeat-controller-operational",
            Heartbeat {
                state: NodeState::Operational,
                counter: 12,
                run_id: 0,
                faults: FaultFlags::NONE,
            }
            .into(),
            NodeId::CONTROLLER,
        ),
        (
            "heartbeat-drive-stopped",
            Heartbeat {
                state: NodeState::Stopped,
                counter: 3,
                run_id: 0,
                faults: FaultFlags::WATCHDOG,
            }
            .into(),
            drive,
        ),
    ];
    let mut seeds: Vec<(String, RawFrame)> = frames
        .into_iter()
        .map(|(name, frame, node)| (name.to_string(), frame.encode(node)))
        .collect();
    let mut bad_crc = Command::new(VoltageVector::V5, true, 42).encode_for(drive);
    bad_crc.data[7] ^= 0x01;
    seeds.push(("command-bad-crc".into(), bad_crc));
    let mut short = Command::new(VoltageVector::V1, true, 43).encode_for(drive);
    short.len = 7;
    seeds.push(("command-short".into(), short));
    seeds.push((
        "foreign-id-dlc-15".into(),
        RawFrame {
            id: 0x7FF,
            len: 15,
            data: [0xFF; 8],
        },
    ));
    seeds
}

trait EncodeFor {
    fn encode_for(self, node: NodeId) -> RawFrame;
}

impl<T: Into<Frame>> EncodeFor for T {
    fn encode_for(self, node: NodeId) -> RawFrame {
        self.into().encode(node)
    }
}

/// Every request kind, as `pmsmctl` sends it.
fn request_seeds() -> Vec<(String, Vec<u8>)> {
    let actions = [
        ("enable", Action::Enable),
        ("disable", Action::Disable),
        ("quick-stop", Action::QuickStop),
        ("clear-faults", Action::ClearFaults),
        (
            "speed",
            Action::Speed {
                rpm: 1000.0,
                ramp_rpm_s: Some(2000.0),
            },
        ),
        (
            "load",
            Action::Load {
                nm: 2.0,
                rise_s: Some(0.01),
            },
        ),
        (
            "controller",
            Action::Controller {
                name: ControllerKind::FtcFtdoPlus,
            },
        ),
        ("status", Action::Status),
        (
            "subscribe",
            Action::Subscribe {
                rate_hz: 100.0,
                fields: Some(vec![Field::SpeedRpm, Field::TeNm]),
            },
        ),
        ("unsubscribe", Action::Unsubscribe),
        (
            "record",
            Action::Record {
                path: "run.csv".into(),
                seconds: 2.0,
                format: Some(RecordFormat::Csv),
                fields: None,
            },
        ),
        (
            "dump",
            Action::Dump {
                path: "flight.csv".into(),
                seconds: Some(0.5),
            },
        ),
    ];
    actions
        .into_iter()
        .enumerate()
        .map(|(i, (name, action))| {
            let request = Request {
                id: Some(i as u64 + 1),
                action,
            };
            let line = serde_json::to_string(&request).expect("a Request serialises");
            (name.to_string(), line.into_bytes())
        })
        .collect()
}

fn status() -> Status {
    Status {
        state: "running".into(),
        statusword: 0x0237,
        controller: "ftc-ftdo-plus".into(),
        speed_rpm: 999.5,
        speed_ref_rpm: 1000.0,
        speed_setpoint_rpm: 1000.0,
        load_nm: 2.0,
        last_command_id: Some(5),
        faults: FaultStatus {
            latched: Some(FaultInfo {
                code: 9,
                name: "over-current".into(),
                cia402_error_code: Some(0x2310),
                period: 20_000,
            }),
            count: 1,
            active_mask: Some(1 << 8),
            latched_mask: Some(1 << 8 | 1 << 22),
            active: Some(vec!["over-current".into()]),
            warnings: Some(vec!["torque-limit".into(), "can-error-passive".into()]),
            snapshot: Some(FaultSnapshot {
                period: 20_000,
                speed_rpm: 998.0,
                speed_ref_rpm: 1000.0,
                i_a_a: Some(12.5),
                i_b_a: None,
                torque_nm: 2.1,
                torque_ref_nm: 2.4,
                flux_wb: 0.175,
                dc_bus_v: 311.0,
            }),
        },
        loop_status: LoopStatus {
            period: 200_001,
            periods: 200_000,
            overruns: 1,
            missed_periods: 1,
            lost_feedback: 2,
            late_feedback: 3,
            bad_frames: 4,
            frames: FrameCounters {
                bad_crc: 1,
                bad_length: 1,
                malformed: 1,
                unknown_id: 1,
                stale_feedback: 2,
                duplicate_feedback: 1,
                ignored: 7,
                ..FrameCounters::default()
            },
            held_with_gates_off: 5,
            wake_latency_us: LatencyUs {
                p50: 4.5,
                p99: 12.0,
                p999: 30.25,
                max: 61.0,
                range_us: 20_000.0,
                beyond_range: 0,
                p50_beyond_range: false,
                p99_beyond_range: false,
                p999_beyond_range: false,
            },
            lag_ms: 0.0,
            max_lag_ms: 0.5,
            telemetry_dropped: 0,
            drive_heartbeat_timeout_periods: 20_000,
        },
        bus: BusStatus {
            interface: "vcan0".into(),
            frames_sent: 400_000,
            frames_received: 399_990,
            errors: 0,
            load_percent: Some(61.5),
        },
        mode: "can".into(),
        uptime_s: 12.5,
        flight_recorder: Some(FlightRecorderStatus {
            ring_periods: 50_000,
            ring_s: 2.5,
            ring_bytes: 5_600_000,
            fault_dump_dir: Some("dumps".into()),
            dumps_written: 1,
            dump_failures: 0,
            last_dump: Some(dump_summary()),
            last_error: None,
        }),
    }
}

fn dump_summary() -> DumpSummary {
    DumpSummary {
        path: "dumps/flight-1766000000-p30512-heartbeat-lost.csv".into(),
        trigger: DumpTrigger::Fault {
            code: 4,
            name: "heartbeat-lost".into(),
        },
        sample_rate_hz: 20_000.0,
        trigger_period: 30_512,
        trigger_t_s: 1.5256,
        before_s: 1.5,
        after_s: 0.5,
        first_period: Some(512),
        last_period: Some(40_512),
        samples: 39_990,
        lost: 11,
        lost_overwritten: 10,
        lost_torn: 1,
        lost_not_written: 0,
        periods_not_run: 0,
        periods_before_start: 0,
    }
}

/// Every line kind the daemon sends.
fn server_message_seeds() -> Vec<(String, Vec<u8>)> {
    let values: BTreeMap<Field, FieldStat> = pmsm_api::ALL_FIELDS
        .iter()
        .enumerate()
        .map(|(i, &f)| {
            let mut s = FieldStat::new(i as f64);
            s.push(-0.5 * i as f64);
            (f, s)
        })
        .collect();
    let messages = [
        ("reply-ok", ServerMessage::Reply(Reply::ok(Some(1)))),
        (
            "reply-error",
            ServerMessage::Reply(Reply::error(
                Some(2),
                &RequestError::new(ErrorCode::OutOfRange, "rpm 9000 is above the limit 3000"),
            )),
        ),
        (
            "reply-applied",
            ServerMessage::Reply(Reply::ok_with(
                Some(3),
                ReplyBody {
                    applied_period: Some(1234),
                    ..ReplyBody::default()
                },
            )),
        ),
        (
            "reply-status",
            ServerMessage::Reply(Reply::ok_with(
                Some(4),
                ReplyBody {
                    status: Some(Box::new(status())),
                    ..ReplyBody::default()
                },
            )),
        ),
        (
            "reply-recording",
            ServerMessage::Reply(Reply::ok_with(
                Some(5),
                ReplyBody {
                    recording: Some(RecordingSummary {
                        path: "run.csv".into(),
                        samples: 40_000,
                        lost: 0,
                        seconds: 2.0,
                        complete: true,
                    }),
                    ..ReplyBody::default()
                },
            )),
        ),
        (
            "reply-dump",
            ServerMessage::Reply(Reply::ok_with(
                Some(6),
                ReplyBody {
                    dump: Some(DumpSummary {
                        trigger: DumpTrigger::Request,
                        ..dump_summary()
                    }),
                    ..ReplyBody::default()
                },
            )),
        ),
        (
            "telemetry",
            ServerMessage::Telemetry(TelemetryWindow {
                seq: 7,
                period: 1400,
                t_s: 0.07,
                samples: 200,
                lost: 0,
                loop_dropped: 0,
                state: "running".into(),
                fault_code: 0,
                active_mask: Some(0),
                latched_mask: Some(0),
                warnings_mask: Some(1),
                first_fault: Some(9),
                last_command_id: Some(3),
                values,
            }),
        ),
    ];
    messages
        .into_iter()
        .map(|(name, m)| {
            let line = serde_json::to_string(&m).expect("a ServerMessage serialises");
            (name.to_string(), line.into_bytes())
        })
        .collect()
}

/// One emulator step: the frame, the time since the previous step, flags.
fn step(raw: &RawFrame, dt_us: u16, flags: u8) -> Vec<u8> {
    let mut out = raw_frame_to_bytes(raw).to_vec();
    out.extend_from_slice(&(dt_us * 100).to_le_bytes());
    out.push(flags);
    out
}

/// A controller's session with the drive: boot-up, enabled Commands each
/// period with a load step, a bad CRC, a lost Command, a late one, and the
/// "stopped" heartbeat that ends the run.
fn emulator_session(free_running: bool) -> Vec<u8> {
    let drive = node(1);
    let heartbeat = |state| {
        Heartbeat {
            state,
            counter: 0,
            run_id: 0,
            faults: FaultFlags::NONE,
        }
        .encode_for(NodeId::CONTROLLER)
    };
    let mut input = vec![u8::from(free_running)];
    input.extend(step(&heartbeat(NodeState::BootUp), 0, FLAG_TICK));
    input.extend(step(&heartbeat(NodeState::Operational), 10, 0));
    input.extend(step(
        &LoadCommand::new(1.5, 2, true, 0).encode_for(drive),
        10,
        0,
    ));
    for k in 0..12u8 {
        let vector = VoltageVector::ALL[usize::from(k % 6) + 1];
        let mut raw = Command::new(vector, true, k).encode_for(drive);
        if k == 5 {
            raw.data[7] ^= 0x40; // a bad CRC
        }
        let dt_us = if k == 8 { 400 } else { 50 }; // Command 8 is late
        if k != 10 {
            // Command 10 is lost.
            input.extend(step(&raw, dt_us, FLAG_TICK));
        }
    }
    input.extend(step(&Command::safe(12).encode_for(drive), 50, FLAG_TICK));
    input.extend(step(&heartbeat(NodeState::Stopped), 50, FLAG_TICK));
    input
}

fn emulator_seeds() -> Vec<(String, Vec<u8>)> {
    vec![
        ("session-lockstep".into(), emulator_session(false)),
        ("session-free-running".into(), emulator_session(true)),
    ]
}

fn fuzz_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Compares the seeds of `target` with `seeds/<target>/`, or rewrites them.
fn check_seeds(target: &str, seeds: &[(String, Vec<u8>)]) {
    let dir = fuzz_dir().join("seeds").join(target);
    if std::env::var_os("PMSM_FUZZ_WRITE_SEEDS").is_some() {
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create the seed directory");
        for (name, bytes) in seeds {
            std::fs::write(dir.join(name), bytes).expect("write a seed");
        }
    }
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e} (PMSM_FUZZ_WRITE_SEEDS=1 writes it)", dir.display()))
        .map(|e| {
            e.expect("a directory entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    on_disk.sort();
    let mut names: Vec<String> = seeds.iter().map(|(n, _)| n.clone()).collect();
    names.sort();
    assert_eq!(
        on_disk, names,
        "seeds of {target} (PMSM_FUZZ_WRITE_SEEDS=1 rewrites them)"
    );
    for (name, bytes) in seeds {
        let disk = std::fs::read(dir.join(name)).expect("read a seed");
        assert_eq!(
            &disk, bytes,
            "{target}/{name} is stale (PMSM_FUZZ_WRITE_SEEDS=1 rewrites it)"
        );
    }
}

/// Every file of `dir` (absent: none) through `check`.
fn replay(dir: &Path, check: impl Fn(&[u8])) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut n = 0;
    for entry in entries {
        let path = entry.expect("a directory entry").path();
        let bytes = std::fs::read(&path).expect("read a corpus file");
        check(&bytes);
        n += 1;
    }
    n
}

fn replay_target(target: &str, check: impl Fn(&[u8]) + Copy) {
    let seeds = replay(&fuzz_dir().join("seeds").join(target), check);
    assert!(seeds > 0, "no seeds for {target}");
    replay(&fuzz_dir().join("corpus").join(target), check);
    replay(&fuzz_dir().join("regressions").join(target), check);
}

#[test]
fn frame_seeds_are_current_and_pass() {
    let seeds: Vec<(String, Vec<u8>)> = frame_seeds()
        .into_iter()
        .map(|(n, raw)| (n, raw_frame_to_bytes(&raw).to_vec()))
        .collect();
    check_seeds("frame_decode", &seeds);
    replay_target("frame_decode", |b| check_decode(&raw_frame_from_bytes(b)));
}

#[test]
fn request_seeds_are_current_and_pass() {
    check_seeds("request_parse", &request_seeds());
    replay_target("request_parse", check_request);
}

#[test]
fn server_message_seeds_are_current_and_pass() {
    check_seeds("server_message", &server_message_seeds());
    replay_target("server_message", check_server_message);
}

#[test]
fn emulator_seeds_are_current_and_pass() {
    check_seeds("emulator_frames", &emulator_seeds());
    replay_target("emulator_frames", check_emulator);
}

#[test]
fn raw_frame_layout_round_trips() {
    for (_, raw) in frame_seeds() {
        assert_eq!(raw_frame_from_bytes(&raw_frame_to_bytes(&raw)), raw);
    }
}
