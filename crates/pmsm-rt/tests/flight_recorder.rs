//! The flight recorder in a running loop: one sample per period, the same
//! values as the loop's telemetry, the lost Feedbacks flagged, the entry
//! into Fault found, and a ring smaller than the run wrapped around.

mod common;

use pmsm_emu::EmuLimits;
use pmsm_rt::{FaultCode, LoopState, RtConfig};
use std::time::Duration;

#[test]
fn the_ring_holds_the_last_periods_as_the_telemetry_saw_them_and_finds_the_fault() {
    // The drive answers 100 Commands, then falls silent: the fifth lost
    // Feedback in a row (period 104) trips the loop into Fault.
    let rt = RtConfig {
        feedback_timeout: Duration::from_millis(100),
        max_consecutive_lost: 5,
        max_periods: Some(110),
        shutdown_timeout: Duration::from_millis(10),
        flight_recorder_periods: 64,
        ..RtConfig::lockstep()
    };
    let rig = common::rig(
        rt,
        common::lockstep_emu(),
        EmuLimits {
            max_commands: Some(100),
            ..EmuLimits::default()
        },
    );
    let c = rig.rt.commander();
    c.set_speed(500.0).unwrap();
    c.enable().unwrap();
    let telemetry = rig.rt.telemetry();
    let flight = rig.rt.flight_recorder();
    assert_eq!(flight.capacity(), 64);
    assert_eq!(flight.period_s(), pmsm_core::SAMPLE_PERIOD_S);
    let stats = rig.rt.start().unwrap().join().unwrap();
    rig.bus.close();
    let _ = rig.emu.join();
    assert_eq!(stats.periods, 110);
    let t: Vec<_> = telemetry.try_iter().collect();
    assert_eq!(t.len(), 110);

    assert_eq!(flight.written(), 110);
    let (entries, first_fault) = flight.fault_entries();
    assert_eq!(entries, 1);
    let first_fault = first_fault.expect("the entry into Fault");
    assert_eq!(
        t[first_fault as usize].state,
        LoopState::Fault(FaultCode::LostFeedback)
    );
    assert_ne!(
        t[first_fault as usize - 1].state,
        t[first_fault as usize].state
    );

    // The ring (64) holds the last 64 of 110: the first 46 are gone.
    let mut out = Vec::new();
    let r = flight.copy(0, 110, &mut out);
    assert!(r.is_err(), "110 samples do not fit a ring of 64");
    let r = flight.copy(40, 110, &mut out).unwrap_err();
    assert_eq!(r.capacity, 64);
    let r = flight.copy(46, 110, &mut out).unwrap();
    assert_eq!((r.copied, r.lost()), (64, 0));
    for (s, tel) in out.iter().zip(&t[46..]) {
        assert_eq!(s.period, tel.period);
        assert_eq!(s.vector, tel.vector_sent);
        assert_eq!(s.state, tel.state);
        assert_eq!(s.speed_ref_rpm, tel.speed_ref_rpm);
        assert_eq!(s.load_measured_nm, tel.load_measured_nm);
        let speed = tel.speed_rpm().unwrap_or(f64::NAN);
        assert!(s.speed_rpm == speed || (s.speed_rpm.is_nan() && speed.is_nan()));
        let ia = tel.currents_a().map_or(f64::NAN, |c| c.0);
        assert!(s.i_a_a == ia || (s.i_a_a.is_nan() && ia.is_nan()));
        assert_eq!(s.feedback_lost, tel.period >= 100, "period {}", tel.period);
        assert!(s.dc_bus_v > 0.0);
    }
    assert!(out.windows(2).all(|p| p[0].period + 1 == p[1].period));
    let r = flight.copy(100, 120, &mut out).unwrap();
    assert_eq!((r.copied, r.not_written), (10, 10));
}
