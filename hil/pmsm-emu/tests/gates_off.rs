//! The drive's "no decision" states put the gates off (pulse inhibit):
//! enable = 0, the watchdog, the controller's "stopped", and the last
//! stage of a free-running vector expiry (vector, then V0 for a grace, then
//! gates off). Driven frame by frame with synthetic clock times.

use pmsm_core::units::rad_s_to_rpm;
use pmsm_core::{MotorParams, VoltageVector, SAMPLE_PERIOD_S};
use pmsm_emu::{EmuConfig, EmuMode, Emulator, VECTOR_LIFETIME_PERIODS, ZERO_VECTOR_GRACE_PERIODS};
use pmsm_plant::{InverterCommand, Plant};
use pmsm_protocol::{Command, Frame, Heartbeat, NodeId, NodeState, RawFrame};

const PERIOD_NS: u64 = 50_000;
const TS: f64 = SAMPLE_PERIOD_S;
const M: MotorParams = MotorParams::PAPER_TABLE1;
/// Synthetic CLOCK_MONOTONIC origin.
const T0_NS: u64 = 5_000_000;

fn node() -> NodeId {
    NodeId::new(1).unwrap()
}

fn emu(mode: EmuMode) -> Emulator {
    booted(
        Emulator::new(EmuConfig {
            mode,
            ..EmuConfig::default()
        })
        .unwrap(),
    )
}

/// The controller's boot-up heartbeat opens the run: the drive acts on
/// Commands only inside one.
fn booted(mut e: Emulator) -> Emulator {
    let boot = Frame::Heartbeat(Heartbeat {
        state: NodeState::BootUp,
        counter: 0,
        run_id: 1,
        faults: pmsm_protocol::FaultFlags::NONE,
    })
    .encode(NodeId::CONTROLLER);
    e.handle_frame(&boot, 0, &mut send).unwrap();
    e
}

fn command(v: VoltageVector, enable: bool, seq: u8) -> RawFrame {
    Frame::Command(Command::new(v, enable, seq)).encode(node())
}

fn send(_: &RawFrame) -> bool {
    true
}

/// The active vector nearest to the rotor's q axis, a period and a half
/// ahead (the vector acts in the next period): a crude motoring commutation.
fn motoring_vector(p: &Plant) -> VoltageVector {
    let s = p.state();
    let ahead = s.theta_e_rad + core::f64::consts::FRAC_PI_2 + 1.5 * TS * M.np() * s.omega_m_rad_s;
    let k = (ahead / core::f64::consts::FRAC_PI_3).round() as i32;
    VoltageVector::active_wrapping(k + 1)
}

/// A test controller: commutates with the current held near 3 A until
/// `speed_rpm`, then disables the drive for `off_periods` (the current
/// dies). Returns the next sequence and the clock time of the next Command.
fn spin_up(e: &mut Emulator, speed_rpm: f64, off_periods: u32) -> (u8, u64) {
    let mut seq = 0u8;
    let mut now = T0_NS;
    while rad_s_to_rpm(e.plant().state().omega_m_rad_s) < speed_rpm {
        let v = motoring_vector(e.plant());
        // Above 3 A, the opposite vector brings the current back.
        let v = if e.plant().state().i_ab.magnitude() > 3.0 {
            VoltageVector::active_wrapping(i32::from(v.index()) + 3)
        } else {
            v
        };
        e.handle_frame(&command(v, true, seq), now, &mut send)
            .unwrap();
        seq = seq.wrapping_add(1);
        now += PERIOD_NS;
        assert!(
            now < T0_NS + 200 * 1_000_000,
            "spin-up takes far less than 0.2 s"
        );
    }
    for _ in 0..off_periods {
        e.handle_frame(&command(VoltageVector::V2, false, seq), now, &mut send)
            .unwrap();
        seq = seq.wrapping_add(1);
        now += PERIOD_NS;
    }
    (seq, now)
}

fn friction_factor(t_s: f64) -> f64 {
    (-M.b_nm_s_rad * t_s / M.j_kg_m2).exp()
}

#[test]
fn a_disabled_drive_has_its_gates_off_in_both_modes() {
    for mode in [EmuMode::Lockstep, EmuMode::FreeRunning] {
        let mut e = emu(mode);
        assert!(e.plant().state().gates_off, "disabled from the start");
        let (mut seq, mut now) = spin_up(&mut e, 1000.0, 0);
        assert!(!e.plant().state().gates_off);
        e.handle_frame(&command(VoltageVector::V2, false, seq), now, &mut send)
            .unwrap();
        seq = seq.wrapping_add(1);
        now += PERIOD_NS;
        assert!(
            e.plant().state().gates_off,
            "{mode:?}: enable = 0 blocks the gates"
        );
        // Under the diode voltage the current dies well within 40 periods
        // (2 ms: Ls |i| / (Vdc/sqrt 3 - psi_r w_e) is ~0.2 ms per ampere);
        // then only friction acts.
        for _ in 0..40 {
            e.handle_frame(&command(VoltageVector::V2, false, seq), now, &mut send)
                .unwrap();
            seq = seq.wrapping_add(1);
            now += PERIOD_NS;
        }
        let s0 = e.plant().state();
        assert_eq!((s0.i_ab.alpha, s0.i_ab.beta), (0.0, 0.0), "{mode:?}");
        for k in 1..=200u32 {
            e.handle_frame(&command(VoltageVector::V2, false, seq), now, &mut send)
                .unwrap();
            seq = seq.wrapping_add(1);
            now += PERIOD_NS;
            let want = s0.omega_m_rad_s * friction_factor(f64::from(k) * TS);
            let got = e.plant().state().omega_m_rad_s;
            assert!(
                (got - want).abs() < 1e-9 * want,
                "{mode:?} k = {k}: {got} vs {want}"
            );
        }
        assert_eq!(
            e.stats().vector_expiries,
            0,
            "{mode:?}: a disabled drive has nothing to expire"
        );
    }
}

#[test]
fn free_running_expiry_goes_vector_then_v0_then_gates_off() {
    // A drive configured with a zero-vector grace (the default has none),
    // so that every stage is exercised.
    const GRACE_PERIODS: f64 = 20.0;
    let mut e = booted(
        Emulator::new(EmuConfig {
            mode: EmuMode::FreeRunning,
            zero_vector_grace_periods: GRACE_PERIODS,
            ..EmuConfig::default()
        })
        .unwrap(),
    );
    let (mut seq, mut now) = spin_up(&mut e, 1000.0, 40);
    let lifetime = VECTOR_LIFETIME_PERIODS * TS;
    let grace = GRACE_PERIODS * TS;
    // (gap in periods, stages the drive must have applied after the vector
    // of the Command before the gap)
    let cases: [(u64, &[(f64, InverterCommand)]); 3] = [
        (1, &[]),
        (
            10,
            &[(lifetime, InverterCommand::Vector(VoltageVector::V0))],
        ),
        (
            40,
            &[
                (lifetime, InverterCommand::Vector(VoltageVector::V0)),
                (lifetime + grace, InverterCommand::GatesOff),
            ],
        ),
    ];
    for (gap, stages) in cases {
        let v = motoring_vector(e.plant());
        e.handle_frame(&command(v, true, seq), now, &mut send)
            .unwrap();
        seq = seq.wrapping_add(1);
        let before = e.stats();
        let mut offline = e.plant().clone();
        let mut at = 0.0;
        for &(until, next) in stages {
            offline.try_advance_inverter(until - at, next).unwrap();
            at = until;
        }
        let gap_s = gap as f64 * TS;
        let next = motoring_vector(e.plant());
        offline
            .try_advance_inverter(gap_s - at, InverterCommand::Vector(next))
            .unwrap();
        now += gap * PERIOD_NS;
        e.handle_frame(&command(next, true, seq), now, &mut send)
            .unwrap();
        seq = seq.wrapping_add(1);
        assert_eq!(e.plant().state(), offline.state(), "gap of {gap} periods");
        let s = e.stats();
        assert_eq!(
            s.vector_expiries - before.vector_expiries,
            u64::from(!stages.is_empty())
        );
        assert_eq!(
            s.gates_off_expiries - before.gates_off_expiries,
            u64::from(stages.len() == 2)
        );
        assert_eq!(s.watchdog_trips, 0, "an expiry is no fault");
        if stages.len() == 2 {
            // 18.75 periods of gates off kill the ~0.4 A the vector and the
            // short circuit built up.
            let i = e.plant().state().i_ab;
            assert_eq!((i.alpha, i.beta), (0.0, 0.0));
        }
        now += PERIOD_NS;
    }
}

#[test]
fn thirty_ms_of_silence_at_1000_rpm_cost_friction_not_a_stop() {
    let mut e = emu(EmuMode::FreeRunning);
    let (seq, now) = spin_up(&mut e, 1000.0, 40);
    // The controller's last Command, then 30 ms of silence: the drive's
    // housekeeping runs every period, as its receive loop does.
    let v = motoring_vector(e.plant());
    e.handle_frame(&command(v, true, seq), now, &mut send)
        .unwrap();
    let start = e.plant().clone();
    let w0 = start.state().omega_m_rad_s;
    let mut tripped_at: Option<(f64, f64)> = None;
    for k in 1..=600u64 {
        e.tick(now + k * PERIOD_NS, &mut send).unwrap();
        if e.stats().watchdog_trips == 1 {
            let s = e.plant().state();
            match tripped_at {
                None => {
                    // The watchdog (200 periods) trips as before, by now
                    // long after the gates went off: no current left.
                    assert!(s.gates_off);
                    assert_eq!((s.i_ab.alpha, s.i_ab.beta), (0.0, 0.0));
                    tripped_at = Some((s.time_s, s.omega_m_rad_s));
                }
                Some((t, w)) => {
                    let want = w * friction_factor(s.time_s - t);
                    assert!((s.omega_m_rad_s - want).abs() < 1e-9 * want, "k = {k}");
                }
            }
        }
    }
    assert!(tripped_at.is_some(), "the watchdog trips after 10 ms");
    let stats = e.stats();
    assert_eq!((stats.vector_expiries, stats.gates_off_expiries), (1, 1));
    let w30 = e.plant().state().omega_m_rad_s;
    let lost_rpm = rad_s_to_rpm(w0 - w30);
    let friction_rpm = rad_s_to_rpm(w0 * (1.0 - friction_factor(0.03)));
    // The old behaviour, V0 after the vector's lifetime, from the same state.
    let lifetime = VECTOR_LIFETIME_PERIODS * TS;
    let mut v0 = start.clone();
    v0.try_advance(lifetime, VoltageVector::V0).unwrap();
    v0.try_advance(0.03 - lifetime, VoltageVector::V0).unwrap();
    let v0_rpm = rad_s_to_rpm(v0.state().omega_m_rad_s);
    println!(
        "30 ms silence from {:.1} rpm: lost {lost_rpm:.2} rpm (friction alone {friction_rpm:.2}); \
         V0 throughout: {v0_rpm:.1} rpm left",
        rad_s_to_rpm(w0)
    );
    // Beyond friction, only what the current does before it dies: it
    // starts at zero, grows at most (2/3 Vdc + e) / Ls under the vector
    // (lifetime t1), at most e / Ls under V0 (grace t2), and then dies under
    // the gates off within Ls i_max / (Vdc/sqrt 3 - e); the torque is at
    // most kt |i| throughout.
    let e_v = M.psi_r_wb * M.np() * w0 * 1.01;
    let (t1, t2) = (lifetime, ZERO_VECTOR_GRACE_PERIODS * TS);
    let i1 = (2.0 / 3.0 * 311.0 + e_v) / M.ls_h * t1;
    let i_max = i1 + e_v / M.ls_h * t2;
    let t3 = M.ls_h * i_max / (311.0 / 3f64.sqrt() - e_v);
    let charge = i1 * t1 / 2.0 + i1 * t2 + e_v / M.ls_h * t2 * t2 / 2.0 + i_max * t3;
    let bound_rpm = rad_s_to_rpm(M.torque_constant_nm_a() * charge / M.j_kg_m2);
    assert!(
        lost_rpm < friction_rpm + bound_rpm,
        "{lost_rpm} rpm, bound {bound_rpm}"
    );
    assert!(w30 > 0.9 * w0, "not a stop");
    assert!(
        v0_rpm < 0.2 * rad_s_to_rpm(w0),
        "V0 for 30 ms nearly stops the motor: {v0_rpm} rpm"
    );
}

#[test]
fn the_controllers_stop_leaves_the_gates_off() {
    let mut e = emu(EmuMode::Lockstep);
    let stopped = Frame::Heartbeat(Heartbeat {
        state: NodeState::Stopped,
        counter: 0,
        run_id: 1,
        faults: pmsm_protocol::FaultFlags::NONE,
    })
    .encode(NodeId::CONTROLLER);
    // Without a run: the gates go off at once.
    e.handle_frame(&command(VoltageVector::V2, true, 0), 0, &mut send)
        .unwrap();
    e.handle_frame(&command(VoltageVector::V2, true, 1), 0, &mut send)
        .unwrap();
    assert!(!e.plant().state().gates_off);
    e.handle_frame(&stopped, 0, &mut send).unwrap();
    assert!(e.plant().state().gates_off);
    assert_eq!(
        e.plant().state().omega_m_rad_s,
        0.0,
        "a new plant for the next run"
    );
}

#[test]
fn the_grace_must_be_a_finite_non_negative_number_of_periods() {
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        let cfg = EmuConfig {
            zero_vector_grace_periods: bad,
            ..EmuConfig::default()
        };
        assert!(Emulator::new(cfg).is_err(), "{bad}");
    }
    let cfg = EmuConfig {
        zero_vector_grace_periods: 0.0,
        ..EmuConfig::default()
    };
    assert!(Emulator::new(cfg).is_ok(), "0: straight to gates off");
}
