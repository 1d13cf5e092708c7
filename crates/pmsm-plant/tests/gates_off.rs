//! The inverter with its gates off (pulse inhibit): the diode bridge.
//! Expectations come from the circuit, not from runs: the decay time of
//! the current under the diode voltage, the friction-only coast, the
//! short-circuit torque of V0, the speed where the bridge rectifies.

use pmsm_core::units::{rad_s_to_rpm, rpm_to_rad_s};
use pmsm_core::{Dq, MotorParams, VoltageVector, SAMPLE_PERIOD_S};
use pmsm_plant::{
    gates_off_limit_speed_rad_s, InverterCommand, LoadEvent, Plant, PlantConfig, PlantState,
};

const M: MotorParams = MotorParams::PAPER_TABLE1;
const VDC: f64 = 311.0;
const SQRT3: f64 = 1.732_050_807_568_877_2;
/// One RK4 sub-step at the default 8 per period.
const SUBSTEP_S: f64 = SAMPLE_PERIOD_S / 8.0;

fn spinning(speed_rpm: f64, i_dq: Dq, theta_m_rad: f64) -> Plant {
    let mut p = Plant::new(PlantConfig {
        initial_theta_m_rad: theta_m_rad,
        ..PlantConfig::default().ideal_sensors()
    });
    p.set_operating_point(rpm_to_rad_s(speed_rpm), i_dq)
        .unwrap();
    p
}

fn gates_off(p: &mut Plant, dt_s: f64) {
    p.try_advance_inverter(dt_s, InverterCommand::GatesOff)
        .unwrap();
}

fn current_a(s: &PlantState) -> f64 {
    s.i_ab.magnitude()
}

/// Runs sub-step by sub-step until the current is exactly zero; the time.
fn time_to_zero_s(p: &mut Plant, limit_s: f64) -> Option<f64> {
    let t0 = p.time_s();
    while p.time_s() - t0 < limit_s {
        gates_off(p, SUBSTEP_S);
        let s = p.state();
        if s.i_ab.alpha == 0.0 && s.i_ab.beta == 0.0 {
            return Some(p.time_s() - t0);
        }
    }
    None
}

#[test]
fn current_dies_within_the_diode_time_and_stays_zero() {
    let i0 = 1.0;
    let w0 = rpm_to_rad_s(1000.0);
    // Within 1 ms the current's torque can raise the speed by at most
    // kt i0 1 ms / J: the largest back-EMF of the decay.
    let w_max = w0 + M.torque_constant_nm_a() * i0 * 1e-3 / M.j_kg_m2;
    let e_max = M.psi_r_wb * M.np() * w_max;
    // The diode vector opposes the current by at least Vdc / sqrt 3 (three
    // phases: within 30 deg of -i; two: Vdc across two phases in series),
    // by at most 2/3 Vdc; the back-EMF and Rs i bound the rest.
    let t_max = M.ls_h * i0 / (VDC / SQRT3 - e_max) + 2.0 * SUBSTEP_S;
    let t_min = M.ls_h * i0 / (2.0 / 3.0 * VDC + M.rs_ohm * i0 + e_max);
    for k in 0..24 {
        let ang = f64::from(k) * core::f64::consts::PI / 12.0;
        let mut p = spinning(1000.0, Dq::new(i0 * ang.cos(), i0 * ang.sin()), 0.3);
        gates_off(&mut p, 0.0);
        let t = time_to_zero_s(&mut p, 1e-3).expect("the current reaches zero");
        assert!(
            t >= t_min && t <= t_max,
            "angle {k}: zero after {t} s, expected {t_min} ..= {t_max}"
        );
        for _ in 0..2000 {
            p.advance_period_inverter(InverterCommand::GatesOff);
            let s = p.state();
            assert_eq!((s.i_ab.alpha, s.i_ab.beta), (0.0, 0.0));
            assert_eq!(s.conducting_phases, 0);
            assert!(s.gates_off);
            assert_eq!(s.torque_em_nm, 0.0);
        }
    }
}

#[test]
fn without_current_the_motor_coasts_on_friction_only() {
    let mut p = spinning(1000.0, Dq::new(0.4, 2.0), 1.1);
    gates_off(&mut p, 0.0);
    time_to_zero_s(&mut p, 1e-3).expect("the current reaches zero");
    let (t0, w0) = (p.time_s(), p.state().omega_m_rad_s);
    for _ in 0..2000 {
        p.advance_period_inverter(InverterCommand::GatesOff);
        let s = p.state();
        let want = w0 * (-M.b_nm_s_rad * (s.time_s - t0) / M.j_kg_m2).exp();
        assert!(
            (s.omega_m_rad_s - want).abs() <= 1e-9 * want,
            "t = {}: {} vs {want}",
            s.time_s,
            s.omega_m_rad_s
        );
    }
    // 100 ms of coasting from ~1000 rpm lose about 5.3 %.
    let lost = rad_s_to_rpm(w0 - p.state().omega_m_rad_s);
    assert!(
        (lost - rad_s_to_rpm(w0) * (1.0 - (-0.1 * M.b_nm_s_rad / M.j_kg_m2).exp())).abs() < 1e-6
    );
    println!(
        "gates off, 100 ms coast from {:.1} rpm: -{lost:.2} rpm",
        rad_s_to_rpm(w0)
    );
}

/// Steady short-circuit torque at electrical speed `w_e`: `u = 0` in the
/// rotor frame.
fn short_circuit_torque_nm(w_m: f64) -> f64 {
    let w_e = M.np() * w_m;
    let z2 = M.rs_ohm * M.rs_ohm + (w_e * M.ls_h) * (w_e * M.ls_h);
    -1.5 * M.np() * M.psi_r_wb * M.psi_r_wb * w_e * M.rs_ohm / z2
}

#[test]
fn the_zero_vector_brakes_with_the_short_circuit_torque() {
    // A huge inertia holds the speed while the current settles (30 ms,
    // about 11 electrical time constants Ls / Rs).
    let mut cfg = PlantConfig::default().ideal_sensors();
    cfg.motor.j_kg_m2 = 1e3;
    let mut p = Plant::new(cfg);
    p.set_operating_point(rpm_to_rad_s(1000.0), Dq::new(0.0, 0.0))
        .unwrap();
    for _ in 0..600 {
        p.advance_period(VoltageVector::V0);
    }
    let s = p.state();
    let want = short_circuit_torque_nm(s.omega_m_rad_s);
    assert!(
        (s.torque_em_nm - want).abs() < 1e-3 * want.abs(),
        "{} vs {want}",
        s.torque_em_nm
    );
    assert!((want + 0.809).abs() < 0.001, "0.81 N m at 1000 rpm: {want}");
    // V0 is a short circuit: the bus delivers nothing.
    assert_eq!(p.bus_energy_j(), 0.0);

    // The real inertia: 10 ms of V0 against 10 ms of gates off.
    let run = |cmd: InverterCommand| {
        let mut p = spinning(1000.0, Dq::new(0.0, 0.0), 0.0);
        p.try_advance_inverter(0.0, cmd).unwrap();
        for _ in 0..200 {
            p.advance_period_inverter(cmd);
        }
        1000.0 - rad_s_to_rpm(p.state().omega_m_rad_s)
    };
    let lost_v0 = run(InverterCommand::Vector(VoltageVector::V0));
    let lost_off = run(InverterCommand::GatesOff);
    let friction = 1000.0 * (1.0 - (-0.01 * M.b_nm_s_rad / M.j_kg_m2).exp());
    assert!(
        (lost_off - friction).abs() < 1e-9,
        "{lost_off} vs {friction}"
    );
    // The short circuit reaches about 0.8 N m after a few Ls/Rs: more than
    // a hundred times the friction torque B w.
    assert!(
        lost_v0 > 100.0 * lost_off,
        "V0 {lost_v0} rpm, gates off {lost_off} rpm"
    );
    println!("10 ms from 1000 rpm: V0 loses {lost_v0:.1} rpm, gates off {lost_off:.3} rpm");
}

#[test]
fn at_standstill_without_current_gates_off_is_v0() {
    for theta in [0.0, 0.77, 4.0] {
        let make = || {
            let mut p = Plant::new(PlantConfig {
                initial_theta_m_rad: theta,
                ..PlantConfig::default()
            });
            p.load_stand()
                .schedule(LoadEvent::Step {
                    at_s: 0.01,
                    torque_nm: 2.0,
                })
                .unwrap();
            p
        };
        let (mut a, mut b) = (make(), make());
        a.try_advance_inverter(0.0, InverterCommand::GatesOff)
            .unwrap();
        for _ in 0..1000 {
            a.advance_period_inverter(InverterCommand::GatesOff);
            b.advance_period(VoltageVector::V0);
            let (sa, sb) = (a.state(), b.state());
            assert_eq!(
                PlantState {
                    gates_off: false,
                    conducting_phases: 3,
                    ..sa
                },
                sb
            );
            assert_eq!(a.sample(), b.sample());
        }
    }
}

#[test]
fn above_the_limit_speed_the_bridge_rectifies_and_brakes() {
    let w_lim = gates_off_limit_speed_rad_s(&M, VDC);
    // Just below: the line-to-line peak stays under the bus; nothing flows.
    let mut p = spinning(rad_s_to_rpm(0.99 * w_lim), Dq::new(0.0, 0.0), 0.2);
    gates_off(&mut p, 0.0);
    for _ in 0..400 {
        p.advance_period_inverter(InverterCommand::GatesOff);
        assert_eq!(current_a(&p.state()), 0.0);
    }
    // Above: current flows into the bus near the line-to-line peaks, the
    // torque opposes the rotation, and the speed falls until the limit.
    let mut p = spinning(rad_s_to_rpm(1.3 * w_lim), Dq::new(0.0, 0.0), 0.2);
    gates_off(&mut p, 0.0);
    let mut peak_a: f64 = 0.0;
    for _ in 0..400 {
        p.advance_period_inverter(InverterCommand::GatesOff);
        let s = p.state();
        peak_a = peak_a.max(current_a(&s));
        assert!(
            s.torque_em_nm <= 1e-9,
            "generating, not motoring: {}",
            s.torque_em_nm
        );
    }
    assert!(peak_a > 0.1, "the bridge conducts: {peak_a} A");
    assert!(p.bus_energy_j() < 0.0);
    let w = p.state().omega_m_rad_s;
    let friction_only = 1.3 * w_lim * (-0.02 * M.b_nm_s_rad / M.j_kg_m2).exp();
    println!(
        "gates off from 1.3 w_lim: peak {peak_a:.2} A, {:.0} rpm after 20 ms (friction alone {:.0}), bus took {:.3} J",
        rad_s_to_rpm(w),
        rad_s_to_rpm(friction_only),
        -p.bus_energy_j()
    );
    assert!(w < friction_only - 1.0);
    assert!(w > w_lim * 0.999);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// Any speed (also above the limit), any current: the bus never takes
    /// energy from... the other way: the motor never takes energy from the bus.
    #[test]
    fn the_motor_never_takes_energy_from_the_bus(
        speed_rpm in -8000.0..8000.0f64,
        i_mag in 0.0..12.0f64,
        i_ang in 0.0..6.3f64,
        theta in 0.0..6.3f64,
    ) {
        let mut p = spinning(speed_rpm, Dq::new(i_mag * i_ang.cos(), i_mag * i_ang.sin()), theta);
        gates_off(&mut p, 0.0);
        let mut worst: f64 = 0.0;
        let mut prev = p.bus_energy_j();
        for _ in 0..2000 {
            gates_off(&mut p, SUBSTEP_S);
            let e = p.bus_energy_j();
            worst = worst.max(e - prev);
            prev = e;
        }
        proptest::prop_assert!(worst <= 0.0, "bus delivered {worst} J in one sub-step");
        proptest::prop_assert!(p.bus_energy_j() <= 0.0);
    }
}

#[test]
fn the_energy_returned_to_the_bus_balances() {
    // Stored (magnetic + kinetic) energy lost during the decay goes to the
    // bus, the copper (at most 1.5 Rs |i0|^2 per second: |i| only falls)
    // and friction (B w^2 between the extreme speeds).
    for (i_dq, speed_rpm) in [
        (Dq::new(0.0, 2.0), 1000.0),
        (Dq::new(0.0, -2.0), 1000.0),
        (Dq::new(-1.5, 1.0), -3000.0),
        (Dq::new(3.0, 0.0), 200.0),
    ] {
        let mut p = spinning(speed_rpm, i_dq, 0.4);
        let i0 = p.state().i_ab.magnitude();
        let stored0 = p.stored_energy_j();
        gates_off(&mut p, 0.0);
        let (mut w_min, mut w_max) = (f64::INFINITY, 0.0f64);
        let t0 = p.time_s();
        loop {
            gates_off(&mut p, SUBSTEP_S);
            let w = p.state().omega_m_rad_s.abs();
            w_min = w_min.min(w);
            w_max = w_max.max(w);
            if current_a(&p.state()) == 0.0 {
                break;
            }
            assert!(p.time_s() - t0 < 2e-3, "the current dies within 2 ms");
        }
        let t = p.time_s() - t0;
        let released = stored0 - p.stored_energy_j();
        let returned = -p.bus_energy_j();
        let hi = released - M.b_nm_s_rad * w_min * w_min * t;
        let lo = released - 1.5 * M.rs_ohm * i0 * i0 * t - M.b_nm_s_rad * w_max * w_max * t;
        assert!(
            returned > 0.0 && returned >= lo && returned <= hi,
            "{i_dq:?} at {speed_rpm} rpm: returned {returned} J, expected {lo} ..= {hi}"
        );
        println!(
            "{i_dq:?} A at {speed_rpm} rpm: zero after {:.1} us, {:.2} mJ back to the bus ({:.2} mJ released)",
            t * 1e6,
            returned * 1e3,
            released * 1e3
        );
    }
}
