//! A whole session against a daemon in this process, driven with
//! `pmsm_api::Client`: the motor does what was asked, checked from
//! telemetry.

mod common;

use common::*;
use pmsm_api::{Action, ControllerKind, Field};
use pmsmd::Pace;
use std::time::Instant;

/// Band around the set-point the speed must stay in, rpm.
const BAND_RPM: f64 = 20.0;

/// How far a controller switch at steady state may move the speed, rpm.
const SWITCH_BAND_RPM: f64 = 20.0;

/// Largest Te* step a switch may make from one sample to the next, N m:
/// under the DTC's own torque ripple (+-0.5 N m at one sample of delay,
/// docs/experiments.md), so the drive cannot tell.
const SWITCH_TORQUE_STEP_NM: f64 = 0.5;

/// A 0.2 s recording of Te* to `file` by its own client, on its own
/// thread (the reply comes when it ends); returns once it has begun.
fn start_recording(
    socket: &std::path::Path,
    file: &std::path::Path,
) -> std::thread::JoinHandle<pmsm_api::Reply> {
    let mut rc = client(socket);
    let action = Action::Record {
        path: file.to_str().expect("a UTF-8 path").to_string(),
        seconds: 0.2,
        format: Some(pmsm_api::RecordFormat::Csv),
        fields: Some(vec![Field::TeRefNm]),
    };
    let recorder = std::thread::spawn(move || rc.request(action).expect("the recording's reply"));
    // The daemon creates the file, then subscribes at once (no await in
    // between); a switch sent after this reaches the loop later.
    let until = Instant::now() + TIMEOUT;
    while !file.exists() {
        assert!(Instant::now() < until, "the recording starts");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    recorder
}

/// Waits for the recording's end; its (period, Te*) rows. It must have lost
/// nothing.
fn finish_recording(
    recorder: std::thread::JoinHandle<pmsm_api::Reply>,
    file: &std::path::Path,
) -> Vec<(u64, f64)> {
    let reply = recorder.join().expect("the recording thread");
    assert!(reply.ok, "{reply:?}");
    let summary = reply.body.recording.expect("a recording summary");
    assert_eq!(summary.lost, 0, "{summary:?}");
    let text = std::fs::read_to_string(file).expect("the recording");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let te_ref = header
        .iter()
        .position(|c| *c == "te_ref_nm")
        .expect("a te_ref_nm column");
    lines
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let cols: Vec<&str> = l.split(',').collect();
            (
                cols[0].parse().expect("a period"),
                cols[te_ref].parse().expect("Te*"),
            )
        })
        .collect()
}

/// The lowest and highest Te* of `windows`, N m.
fn te_ref_range_nm(windows: &[pmsm_api::TelemetryWindow]) -> (f64, f64) {
    windows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), w| {
            let t = w.values[&Field::TeRefNm];
            (lo.min(t.min), hi.max(t.max))
        })
}

#[test]
fn enable_speed_load_status_subscribe_quick_stop_disable() {
    let dir = tempfile::tempdir().unwrap();
    let session = Instant::now();
    let daemon = start(dir.path(), Pace::Max);
    let path = daemon.socket_path().to_path_buf();
    let mut c = client(&path);

    let st = c.status().unwrap();
    assert_eq!(st.state, "disabled");
    assert_eq!(st.mode, "sim");
    assert!(st.loop_status.periods > 0);
    // The loop's 1 s drive heartbeat timeout, in 50 us periods.
    assert_eq!(st.loop_status.drive_heartbeat_timeout_periods, 20_000);

    c.request(Action::Enable).unwrap();
    let reply = c
        .request_with_id(pmsm_api::Request {
            id: Some(42),
            action: Action::Speed {
                rpm: 1000.0,
                ramp_rpm_s: None,
            },
        })
        .unwrap();
    assert!(reply.ok, "{reply:?}");
    assert_eq!(reply.id, Some(42));
    assert!(reply.body.applied_period.is_some());
    let st = c.status().unwrap();
    assert_eq!(st.state, "running");
    assert_eq!(st.statusword, 0x0027);
    assert_eq!(st.last_command_id, Some(42));
    assert_eq!(st.speed_setpoint_rpm, 1000.0);

    // Watch it reach its band and stay there 50 ms (loop time).
    let wall = Instant::now();
    let mut sub = client(&path).subscribe(1000.0, None).unwrap();
    let (_, seen) = wait_until(&mut sub, 5000, 50, |w| in_band(w, 1000.0, BAND_RPM))
        .expect("the speed reaches 1000 rpm +- 20");
    let last = seen.last().unwrap();
    assert_eq!(last.state, "running");
    assert_eq!(last.values.len(), pmsm_api::ALL_FIELDS.len());
    assert!(last.values[&Field::PsiWb].last > 0.0);
    let loop_s = last.t_s - seen[0].t_s;
    println!(
        "in band after {:.3} s of loop time, {:.3} s wall",
        loop_s,
        wall.elapsed().as_secs_f64()
    );

    // A 2 N m load step: the speed dips, then recovers into its band.
    c.request(Action::Load {
        nm: 2.0,
        rise_s: None,
    })
    .unwrap();
    let (_, seen) = wait_until(&mut sub, 5000, 100, |w| {
        in_band(w, 1000.0, BAND_RPM) && w.values[&Field::LoadNm].last > 1.9
    })
    .expect("the speed recovers from the load step");
    let dip = seen
        .iter()
        .map(|w| w.values[&Field::SpeedRpm].min)
        .fold(f64::INFINITY, f64::min);
    println!("load step: lowest speed {dip:.1} rpm");
    assert!(dip < 1000.0, "a load step slows the motor at first");
    let st = c.status().unwrap();
    assert!((st.load_nm - 2.0).abs() < 0.1, "{st:?}");
    assert!((st.speed_rpm - 1000.0).abs() < BAND_RPM, "{st:?}");

    // A controller switch at steady state is bumpless: every ordered pair
    // of controllers once (a tour from FTC+FTDO, the daemon's default),
    // each switch keeping the speed within SWITCH_BAND_RPM of its
    // set-point in every 1 ms window of the 100 ms after it.
    let mut from = ControllerKind::FtcFtdo;
    assert_eq!(c.status().unwrap().controller, from.to_string());
    let mut before = seen.clone();
    for (i, name) in ControllerKind::SWITCH_TOUR.into_iter().enumerate() {
        let (lo_nm, hi_nm) = te_ref_range_nm(&before[before.len().saturating_sub(100)..]);
        // Every sample's Te* around the switch, from a recording.
        let recording = dir.path().join(format!("switch-{i}.csv"));
        let recorder = start_recording(&path, &recording);
        let reply = c.request(Action::Controller { name }).unwrap();
        assert!(reply.ok, "{reply:?}");
        let applied = reply.body.applied_period.expect("the switch's period");
        assert_eq!(c.status().unwrap().controller, name.to_string());
        let after: Vec<_> = (0..100)
            .map(|_| sub.next_window().expect("a telemetry window"))
            .collect();
        let worst = after
            .iter()
            .map(|w| {
                let s = w.values[&Field::SpeedRpm];
                (s.min - 1000.0).abs().max((s.max - 1000.0).abs())
            })
            .fold(0.0, f64::max);
        let (lo_after_nm, hi_after_nm) = te_ref_range_nm(&after);
        println!(
            "switch {from} -> {name}: worst deviation {worst:.1} rpm over 100 ms; Te* \
             {lo_nm:.2}..{hi_nm:.2} N m before, {lo_after_nm:.2}..{hi_after_nm:.2} after"
        );
        assert!(
            worst <= SWITCH_BAND_RPM,
            "{from} -> {name}: the speed left 1000 +- {SWITCH_BAND_RPM} rpm (worst {worst:.1} rpm)"
        );
        assert!(
            hi_after_nm <= 4.0 && lo_after_nm >= -4.0,
            "{from} -> {name}"
        );
        // The Te* step at the switch, sample by sample: the last of the
        // outgoing controller against the first of the incoming one (a
        // 1 ms window mixes it with the incoming law's own ripple: FTC+FTDO
        // spans 1.6..3.2 N m in steady state, P+ESO 1.9..2.4).
        let te_ref = finish_recording(recorder, &recording);
        let at = |period: u64| {
            te_ref
                .iter()
                .find(|(p, _)| *p == period)
                .map(|(_, te)| *te)
                .unwrap_or_else(|| panic!("period {period} is in the recording"))
        };
        let step_nm = (at(applied) - at(applied - 1)).abs();
        println!("    Te* step at the switch (period {applied}): {step_nm:.3} N m");
        assert!(
            step_nm < SWITCH_TORQUE_STEP_NM,
            "{from} -> {name}: Te* stepped {step_nm:.3} N m at the switch"
        );
        // Settle again before the next switch.
        (_, before) =
            wait_until(&mut sub, 5000, 100, |w| in_band(w, 1000.0, BAND_RPM)).expect("settles");
        from = name;
    }

    // A ramp: the reference moves at the asked rate.
    c.request(Action::Speed {
        rpm: 1500.0,
        ramp_rpm_s: Some(5000.0),
    })
    .unwrap();
    let st = c.status().unwrap();
    assert_eq!(st.speed_setpoint_rpm, 1500.0);
    let (t_s, _) = wait_until(&mut sub, 5000, 50, |w| in_band(w, 1500.0, BAND_RPM))
        .expect("the speed reaches 1500 rpm");
    println!("ramp 1000 -> 1500 rpm at 5000 rpm/s: in band after {t_s:.3} s");
    assert!(
        t_s >= 0.09,
        "a 500 rpm ramp at 5000 rpm/s takes 0.1 s, took {t_s}"
    );

    // No window lost anything on a subscriber that reads.
    assert!(
        seen.iter().all(|w| w.lost == 0),
        "{:?}",
        seen.iter().map(|w| w.lost).sum::<u64>()
    );

    // Quick stop: ramps down, then disabled.
    c.request(Action::QuickStop).unwrap();
    let st = c.status().unwrap();
    assert_eq!(st.state, "disabled");
    // The loop disables the drive only once the motor is at standstill
    // (below 10 rpm for 10 ms, pmsm-rt's defaults), not when its reference
    // reached zero.
    assert_eq!(st.speed_ref_rpm, 0.0, "{st:?}");
    println!("quick stop: gates off at {:.1} rpm", st.speed_rpm);
    assert!(st.speed_rpm.abs() < 10.0, "{st:?}");
    c.request(Action::Disable).unwrap();
    assert_eq!(c.status().unwrap().state, "disabled");
    // The loop's counters: nothing missed, nothing lost.
    let l = c.status().unwrap().loop_status;
    assert_eq!(
        (l.overruns, l.missed_periods, l.lost_feedback),
        (0, 0, 0),
        "{l:?}"
    );
    // --pace max: simulated against wall time, printed (never asserted).
    println!(
        "session: {:.2} s simulated in {:.2} s wall",
        l.periods as f64 * pmsm_core::SAMPLE_PERIOD_S,
        session.elapsed().as_secs_f64()
    );
    drop(sub);
    daemon.shutdown().unwrap();
    assert!(!path.exists(), "the socket is removed");
}
