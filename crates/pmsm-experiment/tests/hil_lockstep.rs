//! The whole HIL path in this process, lockstep — real-time loop,
//! protocol frames, emulated drive — reproduces the offline experiment bit
//! for bit: same frames, same arithmetic, whether the drive is served
//! inline on the loop's thread (`HilBus::Sim`, the default) or on a thread
//! of its own across the in-process bus (`HilBus::SimThreaded`).

use pmsm_control::ActuationDelay;
use pmsm_experiment::hil::{HilBus, HilConfig, HilRunner};
use pmsm_experiment::offline::{ClosedLoopConfig, OfflineRunner};
use pmsm_experiment::{ClosedLoopRunner, ControllerKind, LoadSweep, RunError, Scenario, Trace};

fn inline() -> HilBus {
    HilBus::Sim { emu_trace: None }
}

fn threaded() -> HilBus {
    HilBus::SimThreaded { emu_trace: None }
}

#[test]
fn lockstep_hil_trace_equals_offline_trace_sample_for_sample() {
    assert_hil_equals_offline(ActuationDelay::OneSample, inline());
}

/// The two-sample schedule (the loop steps on Feedback k-1 in period k)
/// against the offline runner's one-element FIFO: the same, bit for bit.
#[test]
fn two_sample_lockstep_hil_trace_equals_the_two_sample_offline_trace() {
    assert_hil_equals_offline(ActuationDelay::TwoSample, inline());
}

#[test]
fn threaded_lockstep_hil_trace_equals_offline_trace_sample_for_sample() {
    assert_hil_equals_offline(ActuationDelay::OneSample, threaded());
}

#[test]
fn two_sample_threaded_lockstep_hil_trace_equals_the_two_sample_offline_trace() {
    assert_hil_equals_offline(ActuationDelay::TwoSample, threaded());
}

fn assert_hil_equals_offline(delay: ActuationDelay, bus: HilBus) {
    let scenario = Scenario::paper();
    let config = ClosedLoopConfig::paper_with_delay(delay);
    for kind in ControllerKind::ALL {
        let offline = OfflineRunner::new(config)
            .run(&scenario, kind, &|_| {})
            .expect("offline run");
        let mut hil = HilRunner::new(HilConfig {
            closed_loop: config,
            ..HilConfig::paper(bus.clone())
        });
        let over_bus = hil.run(&scenario, kind, &|_| {}).expect("HIL run");
        assert_eq!(over_bus.len(), scenario.sample_count(), "{kind:?}");
        assert_eq!(over_bus.len(), offline.len(), "{kind:?}");
        for k in 0..offline.len() {
            assert_eq!(
                over_bus.time_s[k], offline.time_s[k],
                "{kind:?} time at k={k}"
            );
            assert_eq!(
                over_bus.speed_rpm[k], offline.speed_rpm[k],
                "{kind:?} speed at k={k}"
            );
            assert_eq!(
                over_bus.torque_em_nm[k], offline.torque_em_nm[k],
                "{kind:?} torque at k={k}"
            );
            assert_eq!(
                over_bus.torque_ref_nm[k], offline.torque_ref_nm[k],
                "{kind:?} torque reference at k={k}"
            );
            assert_eq!(
                over_bus.load_torque_nm[k], offline.load_torque_nm[k],
                "{kind:?} load at k={k}"
            );
            assert_eq!(
                over_bus.flux_wb[k], offline.flux_wb[k],
                "{kind:?} flux at k={k}"
            );
        }
        // The run actually went over the bus: every period answered.
        let summary = hil.last_run().expect("summary of the run");
        // One more period with two samples of delay: the last sample is
        // stepped on in it.
        assert_eq!(
            summary.periods,
            (scenario.sample_count() + delay.periods() - 1) as u64
        );
        assert_eq!(summary.lost_feedback, 0);
        assert_eq!(summary.late_feedback, 0);
        // A drive on its own thread answers across a hand-off, timed; one
        // served inline answers inside the send, and nothing is timed.
        match bus {
            HilBus::SimThreaded { .. } => {
                assert!(summary.round_trip_p50_ns.is_some_and(|ns| ns > 0))
            }
            _ => assert_eq!(summary.round_trip_p50_ns, None),
        }
    }
}

/// Every instant of the paper's load-instant sweep (eight fractions of a
/// period over almost three periods) crosses the bus in the LoadCommand
/// frame, and the drive applies it where the offline plant does: the trace
/// is bit for bit the offline one at every offset, at one and at two
/// samples of delay. A shortened scenario (load at 40 ms of 60 ms) keeps
/// the 4 x 8 x 2 runs quick; the sweep's instants are the paper's.
#[test]
fn every_sweep_instant_over_the_bus_equals_offline_at_one_and_two_samples_of_delay() {
    let base = Scenario {
        duration_s: 0.06,
        load_step_at_s: 0.04,
        ripple_window_start_s: 0.03,
        ..Scenario::paper()
    };
    let sweep = LoadSweep::paper(&base);
    assert_eq!(sweep.offsets_s.len(), 8);
    for delay in [ActuationDelay::OneSample, ActuationDelay::TwoSample] {
        let config = ClosedLoopConfig::paper_with_delay(delay);
        let mut hil = HilRunner::new(HilConfig {
            closed_loop: config,
            ..HilConfig::paper(inline())
        });
        for &offset in &sweep.offsets_s {
            let scenario = base.with_load_step_at(base.load_step_at_s + offset);
            for kind in ControllerKind::ALL {
                let offline = OfflineRunner::new(config)
                    .run(&scenario, kind, &|_| {})
                    .expect("offline run");
                let over_bus = hil.run(&scenario, kind, &|_| {}).expect("HIL run");
                let what = format!("{kind:?}, {delay:?}, offset {offset:e} s");
                assert_traces_equal(&over_bus, &offline, &what);
                // The load did land inside the run, between two samples
                // except at offset 0.
                let k = offline
                    .load_torque_nm
                    .iter()
                    .position(|&t| t != 0.0)
                    .expect("the load acted");
                let landed_s = scenario.load_step_at_s;
                assert!(offline.time_s[k] >= landed_s, "{what}");
                assert!(offline.time_s[k - 1] < landed_s, "{what}");
            }
        }
    }
}

/// A threaded drive places a sub-period instant the same way (one offset,
/// one controller: the drive code is the same, only the thread differs).
#[test]
fn a_threaded_drive_places_a_sub_period_instant_as_offline() {
    let base = Scenario {
        duration_s: 0.06,
        load_step_at_s: 0.04,
        ripple_window_start_s: 0.03,
        ..Scenario::paper()
    };
    let scenario = base.with_load_step_at(0.04 + 0.37 * base.sample_period_s);
    let config = ClosedLoopConfig::paper();
    let offline = OfflineRunner::new(config)
        .run(&scenario, ControllerKind::FtcFtdo, &|_| {})
        .expect("offline run");
    let mut hil = HilRunner::new(HilConfig::paper(threaded()));
    let over_bus = hil
        .run(&scenario, ControllerKind::FtcFtdo, &|_| {})
        .expect("HIL run");
    assert_traces_equal(&over_bus, &offline, "threaded, 0.37 Ts");
}

fn assert_traces_equal(over_bus: &Trace, offline: &Trace, what: &str) {
    assert_eq!(over_bus.len(), offline.len(), "{what}");
    let columns = [
        ("time", &over_bus.time_s, &offline.time_s),
        ("speed", &over_bus.speed_rpm, &offline.speed_rpm),
        ("torque", &over_bus.torque_em_nm, &offline.torque_em_nm),
        (
            "torque ref",
            &over_bus.torque_ref_nm,
            &offline.torque_ref_nm,
        ),
        ("load", &over_bus.load_torque_nm, &offline.load_torque_nm),
        ("flux", &over_bus.flux_wb, &offline.flux_wb),
    ];
    for (name, a, b) in columns {
        if let Some(k) = (0..a.len()).find(|&k| a[k].to_bits() != b[k].to_bits()) {
            panic!(
                "{what}: {name} differs at k={k}: {} over the bus, {} offline",
                a[k], b[k]
            );
        }
    }
}

#[test]
fn load_instants_the_frame_cannot_carry_are_refused_with_a_reason() {
    // 0.123 Ts = 6.15 us into the period: off the 500 ns grid.
    let scenario = Scenario::paper().with_load_step_at(0.3 + 0.123 * 50e-6);
    for bus in [inline(), threaded()] {
        let mut hil = HilRunner::new(HilConfig::paper(bus));
        match hil.run(&scenario, ControllerKind::Pi, &|_| {}) {
            Err(RunError::Setup { reason, .. }) => {
                assert!(reason.contains("steps of 500 ns"), "{reason}");
                assert!(reason.contains("never moved"), "{reason}");
            }
            other => panic!("expected a setup error, got {other:?}"),
        }
    }
    // A torque off the 1 mN m grid is refused too.
    let scenario = Scenario {
        load_torque_nm: 2.0005,
        ..Scenario::paper()
    };
    let mut hil = HilRunner::new(HilConfig::paper(inline()));
    match hil.run(&scenario, ControllerKind::Pi, &|_| {}) {
        Err(RunError::Setup { reason, .. }) => assert!(reason.contains("1 mN m grid"), "{reason}"),
        other => panic!("expected a setup error, got {other:?}"),
    }
}

/// Both in-process drives write the same emulator trace file, run after
/// run, numbered as one emulator process numbers them.
#[test]
fn both_in_process_drives_write_the_same_emulator_trace() {
    let dir = std::env::temp_dir().join(format!("pmsm-hil-emu-trace-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = Scenario {
        duration_s: 0.01,
        load_step_at_s: 0.005,
        ripple_window_start_s: 0.0,
        ..Scenario::paper()
    };
    let mut files = Vec::new();
    for (name, bus) in [
        (
            "inline.csv",
            HilBus::Sim {
                emu_trace: Some(dir.join("inline.csv")),
            },
        ),
        (
            "threaded.csv",
            HilBus::SimThreaded {
                emu_trace: Some(dir.join("threaded.csv")),
            },
        ),
    ] {
        let mut hil = HilRunner::new(HilConfig::paper(bus));
        for kind in [ControllerKind::Pi, ControllerKind::FtcFtdo] {
            hil.run(&scenario, kind, &|_| {}).expect("HIL run");
        }
        files.push(std::fs::read_to_string(dir.join(name)).unwrap());
    }
    let runs = pmsm_emu::trace::read_runs_csv(&dir.join("inline.csv")).unwrap();
    assert_eq!(runs.len(), 2);
    assert_eq!(runs[1].index, 1);
    assert_eq!(runs[0].points.len(), scenario.sample_count());
    assert_eq!(files[0], files[1]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_failed_transport_keeps_the_error_behind_it() {
    // `lo` exists on every Linux host but is no CAN interface: the bus
    // refuses it, and the run error carries the bus error as its source.
    let mut hil = HilRunner::new(HilConfig::paper(HilBus::SocketCan {
        ifname: "lo".into(),
        trace_dir: std::env::temp_dir(),
    }));
    let err = hil
        .run(&Scenario::paper(), ControllerKind::Pi, &|_| {})
        .unwrap_err();
    let RunError::Transport {
        ref what,
        source: Some(ref source),
    } = err
    else {
        panic!("expected a transport error with a source, got {err:?}");
    };
    assert_eq!(what, "opening lo");
    let bus = source.get().downcast_ref::<pmsm_bus::BusError>();
    assert!(
        matches!(bus, Some(pmsm_bus::BusError::NotCanInterface { .. })),
        "{source:?}"
    );
    let chain = std::error::Error::source(&err).map(|s| s.to_string());
    assert_eq!(chain, Some(source.to_string()));
    // Said once: the message names what failed, the source says why.
    assert!(!err.to_string().contains("not a CAN interface"), "{err}");
}
