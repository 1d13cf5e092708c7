//! The drive's own protection, frame by frame in lockstep: each trip
//! latches its bit, the Feedback of the Command that saw it already
//! answers with the gates off, DriveStatus and Heartbeat report it until a
//! fault reset finds the cause gone; enable alone clears nothing; the
//! command timeout brakes (V0) where configured.

use pmsm_core::VoltageVector;
use pmsm_emu::{
    DcBusInjection, EmuConfig, EmuMode, Emulator, FaultInjection, ProtectionConfig, SafeReaction,
};
use pmsm_plant::InverterCommand;
use pmsm_protocol::{Command, FaultFlags, Frame, Heartbeat, NodeId, NodeState, RawFrame};

fn node() -> NodeId {
    NodeId::new(1).unwrap()
}

fn emu(cfg: EmuConfig) -> Emulator {
    Emulator::new(EmuConfig {
        mode: EmuMode::Lockstep,
        // DriveStatus and heartbeat every other period (one slow frame per
        // period).
        status_every_periods: 2,
        heartbeat_every_periods: 2,
        load_feedback_every_periods: 1_000_000,
        ..cfg
    })
    .unwrap()
}

fn feed(e: &mut Emulator, raw: &RawFrame) -> Vec<Frame> {
    let mut out = Vec::new();
    e.handle_frame(raw, 0, &mut |f: &RawFrame| {
        out.push(Frame::decode(f).expect("valid frames").1);
        true
    })
    .unwrap();
    out
}

fn command(seq: u8, reset: bool) -> RawFrame {
    let c = Command::new(VoltageVector::V2, true, seq);
    Frame::Command(if reset { c.with_fault_reset() } else { c }).encode(node())
}

fn boot(e: &mut Emulator) {
    let hb = Heartbeat {
        state: NodeState::BootUp,
        counter: 0,
        run_id: 1,
        faults: FaultFlags::NONE,
    };
    feed(e, &Frame::Heartbeat(hb).encode(NodeId::CONTROLLER));
}

/// The last DriveStatus and Heartbeat fault bits seen.
#[derive(Default)]
struct Seen {
    status: Option<FaultFlags>,
    heartbeat: Option<FaultFlags>,
}

impl Seen {
    /// The Feedback's enabled bit of one Command's answer; notes the slow
    /// frames.
    fn answer(&mut self, frames: &[Frame]) -> bool {
        let mut enabled = None;
        for f in frames {
            match f {
                Frame::Feedback(fb) => enabled = Some(fb.enabled),
                Frame::DriveStatus(s) => self.status = Some(s.faults),
                Frame::Heartbeat(h) => self.heartbeat = Some(h.faults),
                _ => {}
            }
        }
        enabled.expect("a Feedback")
    }

    fn both_contain(&self, flag: FaultFlags) -> bool {
        self.status.is_some_and(|f| f.contains(flag))
            && self.heartbeat.is_some_and(|f| f.contains(flag))
    }

    fn both_clear(&self) -> bool {
        self.status.is_some_and(|f| f.is_empty()) && self.heartbeat.is_some_and(|f| f.is_empty())
    }
}

#[test]
fn an_injected_over_current_trips_in_its_period_and_clears_only_on_a_reset() {
    let mut e = emu(EmuConfig {
        inject: FaultInjection {
            over_current_at_period: Some(3),
            ..FaultInjection::default()
        },
        ..EmuConfig::default()
    });
    boot(&mut e);
    let mut seen = Seen::default();
    for k in 0..3 {
        assert!(seen.answer(&feed(&mut e, &command(k, false))));
    }
    // Period 3: the Feedback of the Command that saw it says gates off.
    assert!(!seen.answer(&feed(&mut e, &command(3, false))));
    assert_eq!(e.plant().latched_command(), InverterCommand::GatesOff);
    assert_eq!(e.stats().protection_trips, 1);
    // Reported until cleared, by status and heartbeat; enable does nothing.
    let mut seen = Seen::default();
    for k in 4..10 {
        assert!(!seen.answer(&feed(&mut e, &command(k, false))));
    }
    assert!(
        seen.both_contain(FaultFlags::OVER_CURRENT),
        "never 'no error'"
    );
    // The reset: the cause is gone (one-shot injection), control resumes.
    assert!(seen.answer(&feed(&mut e, &command(10, true))));
    assert_eq!(e.stats().fault_resets, 1);
    let mut seen = Seen::default();
    for k in 11..15 {
        assert!(seen.answer(&feed(&mut e, &command(k, false))));
    }
    assert!(seen.both_clear());
}

#[test]
fn a_dc_bus_excursion_trips_and_a_reset_during_it_is_refused() {
    // 0.2 V per period down from 311 V towards 300 V from period 2 for 20
    // periods, then back; the window's floor at 310 V.
    let mut e = emu(EmuConfig {
        inject: FaultInjection {
            dc_bus: Some(DcBusInjection {
                from_period: 2,
                periods: 20,
                volts: 300.0,
            }),
            ..FaultInjection::default()
        },
        protection: ProtectionConfig {
            dc_bus_min_v: 310.0,
            ..ProtectionConfig::default()
        },
        ..EmuConfig::default()
    });
    boot(&mut e);
    let mut seen = Seen::default();
    let mut seq = 0u8;
    let mut next = |e: &mut Emulator, reset: bool| {
        let frames = feed(e, &command(seq, reset));
        seq = seq.wrapping_add(1);
        frames
    };
    // Below 310 V from period 8 (311 - 0.2 * 6 = 309.8).
    for k in 0..8 {
        assert!(seen.answer(&next(&mut e, false)), "period {k}");
    }
    assert!(!seen.answer(&next(&mut e, false)), "period 8 trips");
    let mut dc = None;
    for _ in 9..20 {
        // Still below: a reset keeps the fault.
        let frames = next(&mut e, true);
        assert!(!seen.answer(&frames));
        dc = frames
            .iter()
            .find_map(|f| match f {
                Frame::DriveStatus(s) => Some(s.dc_bus_v()),
                _ => None,
            })
            .or(dc);
    }
    assert!(
        dc.is_some_and(|v| v < 310.0),
        "the status reports the bus it measures: {dc:?}"
    );
    assert!(seen.both_contain(FaultFlags::DC_BUS));
    // Back above 310 V by period 40; the reset clears it.
    for _ in 20..40 {
        next(&mut e, false);
    }
    assert!(seen.answer(&next(&mut e, true)));
}

#[test]
fn over_speed_trips_within_a_period_of_its_level() {
    let mut e = emu(EmuConfig {
        protection: ProtectionConfig {
            over_speed_rpm: 50.0,
            ..ProtectionConfig::default()
        },
        ..EmuConfig::default()
    });
    boot(&mut e);
    let mut seen = Seen::default();
    let mut before_rpm = 0.0;
    let mut seq = 0u8;
    for _ in 0..200 {
        before_rpm = pmsm_core::units::rad_s_to_rpm(e.plant().state().omega_m_rad_s);
        seq = seq.wrapping_add(1);
        if !seen.answer(&feed(&mut e, &command(seq, false))) {
            break;
        }
    }
    let rpm = pmsm_core::units::rad_s_to_rpm(e.plant().state().omega_m_rad_s);
    assert!(
        before_rpm <= 50.0 && rpm > 50.0,
        "{before_rpm} -> {rpm} rpm"
    );
    assert_eq!(e.plant().latched_command(), InverterCommand::GatesOff);
    for _ in 0..4 {
        seq = seq.wrapping_add(1);
        seen.answer(&feed(&mut e, &command(seq, false)));
    }
    assert!(seen.both_contain(FaultFlags::OVER_SPEED));
}

#[test]
fn the_command_timeout_brakes_when_configured() {
    let mut e = emu(EmuConfig {
        watchdog_periods: 3,
        protection: ProtectionConfig {
            timeout_reaction: SafeReaction::Brake,
            ..ProtectionConfig::default()
        },
        ..EmuConfig::default()
    });
    boot(&mut e);
    let mut seen = Seen::default();
    seen.answer(&feed(&mut e, &command(0, false)));
    let mut bad = command(1, false);
    bad.data[7] ^= 1;
    for _ in 0..3 {
        feed(&mut e, &bad);
    }
    assert_eq!(e.stats().watchdog_trips, 1);
    assert_eq!(
        e.plant().latched_command(),
        InverterCommand::Vector(VoltageVector::V0),
        "short-circuit brake, not coasting"
    );
    for k in 1..5 {
        assert!(!seen.answer(&feed(&mut e, &command(k, false))));
        assert_eq!(
            e.plant().latched_command(),
            InverterCommand::Vector(VoltageVector::V0)
        );
    }
    assert!(seen.both_contain(FaultFlags::WATCHDOG));
    assert!(seen.answer(&feed(&mut e, &command(5, true))));
}
