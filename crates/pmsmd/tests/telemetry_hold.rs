//! At `pace = "max"` the embedded drive has no schedule to keep, so the
//! telemetry chain holds the loop for a slow reader instead of dropping its
//! samples: a stream there is complete whatever the host's load. A reader
//! that stops reading costs the loop the hold once, never a hang.

mod common;

use common::*;
use pmsm_api::{Action, Field};
use pmsmd::{Daemon, Pace};
use std::time::{Duration, Instant};

#[test]
fn a_slow_reader_at_max_pace_gets_every_sample_and_holds_the_loop() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let mut config = config(dir, Pace::Max);
    // Two batches in the broadcast, so the fan-out (and through it the
    // loop) must wait for this reader rather than buffer ahead of it.
    config.telemetry.broadcast_batches = 2;
    let daemon = Daemon::start(config).expect("daemon starts");
    let mut c = client(&socket(dir));
    c.request(Action::Enable).unwrap();
    c.request(Action::Speed {
        rpm: 1000.0,
        ramp_rpm_s: None,
    })
    .unwrap();
    // A window every period, read at most 10 000 a second.
    let mut sub = client(&socket(dir))
        .subscribe(20_000.0, Some(vec![Field::SpeedRpm]))
        .unwrap();
    let mut last_period = None;
    for i in 0..6000u64 {
        let w = sub.next_window().expect("a window");
        assert_eq!(w.seq, i, "windows in sequence");
        assert_eq!((w.lost, w.loop_dropped, w.samples), (0, 0, 1), "{w:?}");
        if let Some(p) = last_period {
            assert_eq!(w.period, p + 1, "every period");
        }
        last_period = Some(w.period);
        if i % 10 == 9 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let read_until = last_period.unwrap();
    let st = c.status().unwrap();
    assert_eq!(st.loop_status.telemetry_dropped, 0, "{:?}", st.loop_status);
    // Held: the loop is ahead of the reader by no more than what the
    // chain holds (loop channel 8192, broadcast 2 x 1024, the connection's
    // queue and socket), not by the 100 000s of periods it would have run
    // unheld in the reader's 0.6 s.
    // `period` is the index the windows carry, and the status knows at
    // least the newest window read.
    assert!(
        st.loop_status.period >= read_until,
        "status period {} behind the window read at {read_until}",
        st.loop_status.period
    );
    let ahead = st.loop_status.period - read_until;
    println!(
        "loop at period {}, read to {read_until}: {ahead} ahead",
        st.loop_status.period
    );
    assert!(
        ahead < 40_000,
        "the loop ran {ahead} periods ahead of its reader"
    );
    drop(sub);
    daemon.shutdown().expect("clean shutdown");
}

#[test]
fn a_reader_that_stops_reading_costs_the_loop_the_hold_once() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let mut config = config(dir, Pace::Max);
    config.telemetry.broadcast_batches = 2;
    let daemon = Daemon::start(config).expect("daemon starts");
    let mut c = client(&socket(dir));
    let _sub = client(&socket(dir))
        .subscribe(20_000.0, Some(vec![Field::SpeedRpm]))
        .unwrap();
    // The subscriber never reads: the loop is held up to the hold (1 s at
    // each of the fan-out and the subscription), then runs on.
    let at = |c: &mut pmsm_api::Client| c.status().unwrap().loop_status.periods;
    let started = Instant::now();
    let before = at(&mut c);
    let mut after = before;
    while after < before + 200_000 {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the loop stays held behind a stalled reader ({after} periods)"
        );
        std::thread::sleep(Duration::from_millis(50));
        after = at(&mut c);
    }
    daemon.shutdown().expect("clean shutdown");
}
