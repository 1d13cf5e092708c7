//! Bad input on the socket gets a clear error and changes nothing; many
//! clients, and clients that never read, leave the daemon and the loop
//! running.

mod common;

use common::*;
use pmsm_api::{Action, ErrorCode, ServerMessage, Status};
use pmsmd::Pace;
use std::io::Write;
use std::os::unix::net::UnixStream;
use std::time::Duration;

/// What a bad line must not change.
fn fingerprint(s: &Status) -> (String, f64, f64, String) {
    (
        s.state.clone(),
        s.speed_setpoint_rpm,
        s.load_nm.round(),
        s.controller.clone(),
    )
}

fn refused_with(c: &mut pmsm_api::Client, line: &[u8], code: ErrorCode) -> String {
    let mut bytes = line.to_vec();
    bytes.push(b'\n');
    c.send_raw(&bytes).unwrap();
    match c.read_message().unwrap() {
        ServerMessage::Reply(r) => {
            assert!(!r.ok, "{r:?}");
            let e = r.error.expect("a refusal has an error");
            assert_eq!(
                e.code,
                code,
                "{}: {}",
                String::from_utf8_lossy(&line[..line.len().min(80)]),
                e.reason
            );
            assert!(!e.reason.is_empty());
            e.reason
        }
        other => panic!("expected a reply, got {other:?}"),
    }
}

#[test]
fn bad_lines_are_refused_with_a_reason_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let daemon = start(dir.path(), Pace::Factor(1.0));
    let mut c = client(daemon.socket_path());
    c.request(Action::Enable).unwrap();
    c.request(Action::Speed {
        rpm: 500.0,
        ramp_rpm_s: None,
    })
    .unwrap();
    let before = c.status().unwrap();

    let nested = format!("{}{}", "[".repeat(5000), "]".repeat(5000));
    let cases: Vec<(Vec<u8>, ErrorCode)> = vec![
        (b"not json".to_vec(), ErrorCode::Malformed),
        (br#"{"cmd":"warp"}"#.to_vec(), ErrorCode::InvalidRequest),
        (br#"{"cmd":"speed"}"#.to_vec(), ErrorCode::InvalidRequest),
        (
            br#"{"cmd":"speed","rpm":"fast"}"#.to_vec(),
            ErrorCode::InvalidRequest,
        ),
        (
            br#"{"cmd":"speed","rpm":NaN}"#.to_vec(),
            ErrorCode::Malformed,
        ),
        (
            br#"{"cmd":"speed","rpm":1e999}"#.to_vec(),
            ErrorCode::Malformed,
        ),
        (
            br#"{"cmd":"speed","rpm":-Infinity}"#.to_vec(),
            ErrorCode::Malformed,
        ),
        (
            br#"{"cmd":"speed","rpm":5000}"#.to_vec(),
            ErrorCode::OutOfRange,
        ),
        (br#"{"cmd":"load","nm":50}"#.to_vec(), ErrorCode::OutOfRange),
        (
            br#"{"cmd":"subscribe","rate_hz":1e9}"#.to_vec(),
            ErrorCode::OutOfRange,
        ),
        (
            br#"{"cmd":"record","path":"/nonexistent/dir/r.csv","seconds":1}"#.to_vec(),
            ErrorCode::Io,
        ),
        (
            b"{\"cmd\":\"status\"\xff\xfe}".to_vec(),
            ErrorCode::Malformed,
        ),
        (nested.into_bytes(), ErrorCode::Malformed),
        (vec![b'x'; 1 << 20], ErrorCode::LineTooLong),
    ];
    for (line, code) in &cases {
        let reason = refused_with(&mut c, line, *code);
        println!("{code:?}: {reason}");
    }
    // The id of a request refused for its content is echoed.
    let r = c
        .request_with_id(pmsm_api::Request {
            id: Some(9),
            action: Action::Speed {
                rpm: 1e6,
                ramp_rpm_s: None,
            },
        })
        .unwrap();
    assert_eq!((r.id, r.ok), (Some(9), false));
    let r = c
        .request_with_id(pmsm_api::Request {
            id: Some(1 << 63),
            action: Action::Status,
        })
        .unwrap();
    assert_eq!(
        (r.id, r.ok),
        (Some(1 << 63), false),
        "ids from 2^63 on are the daemon's"
    );
    let after = c.status().unwrap();
    assert_eq!(fingerprint(&after), fingerprint(&before));
    assert!(after.loop_status.periods > before.loop_status.periods);
    assert_eq!(after.loop_status.missed_periods, 0);
    assert_eq!(after.loop_status.overruns, 0);
    daemon.shutdown().unwrap();
}

#[test]
fn fifty_clients_that_never_read_leave_the_daemon_and_the_loop_running() {
    let dir = tempfile::tempdir().unwrap();
    let daemon = start(dir.path(), Pace::Factor(1.0));
    let path = daemon.socket_path().to_path_buf();
    let mut c = client(&path);
    let before = c.status().unwrap();
    let mut silent = Vec::new();
    for i in 0..50 {
        let mut s = UnixStream::connect(&path).unwrap();
        if i % 2 == 0 {
            // Asks for everything at full rate, then never reads.
            s.write_all(b"{\"cmd\":\"subscribe\",\"rate_hz\":20000}\n")
                .unwrap();
        }
        silent.push(s);
    }
    // A second of loop time with them hanging on.
    std::thread::sleep(Duration::from_secs(1));
    for _ in 0..20 {
        let st = c.status().unwrap();
        assert_eq!(st.state, before.state);
    }
    let mut sub = client(&path).subscribe(100.0, None).unwrap();
    let w = sub.next_window().unwrap();
    assert_eq!(w.lost, 0);
    let after = c.status().unwrap();
    println!(
        "periods {} -> {}, lag {:.1} ms (max {:.1}), uptime {:.2} s",
        before.loop_status.periods,
        after.loop_status.periods,
        after.loop_status.lag_ms,
        after.loop_status.max_lag_ms,
        after.uptime_s
    );
    assert!(after.loop_status.periods > before.loop_status.periods);
    assert_eq!(
        after.loop_status.missed_periods, 0,
        "{:?}",
        after.loop_status
    );
    assert_eq!(after.loop_status.overruns, 0);
    drop(silent);
    daemon.shutdown().unwrap();
}
