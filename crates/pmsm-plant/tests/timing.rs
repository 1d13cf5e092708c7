//! The one-sample delay, bit-for-bit equivalence of the two advance calls,
//! and load instants inside a period.

use pmsm_core::{Dq, MotorParams, VoltageVector, SAMPLE_PERIOD_S};
use pmsm_plant::{LoadCharacteristic, LoadEvent, Plant, PlantConfig, PlantState};

const TS: f64 = SAMPLE_PERIOD_S;

#[test]
fn a_vector_acts_only_in_the_period_after_it_is_passed() {
    let mut plant = Plant::new(PlantConfig::default().ideal_sensors());
    assert_eq!(plant.state().applied_vector, VoltageVector::V0);
    // Period 0: V1 is passed, V0 (the initial latch) acts: nothing moves.
    plant.advance_period(VoltageVector::V1);
    let s = plant.state();
    assert_eq!((s.i_ab.alpha, s.i_ab.beta), (0.0, 0.0));
    assert_eq!(s.applied_vector, VoltageVector::V1);
    // Period 1: V4 is passed, V1 acts: i_alpha rises by about V Ts / L.
    plant.advance_period(VoltageVector::V4);
    let rise = plant.state().i_ab.alpha;
    let v_over_l = 2.0 / 3.0 * 311.0 / 26e-3;
    assert!(
        rise > 0.99 * v_over_l * TS && rise < v_over_l * TS,
        "{rise}"
    );
    assert!(plant.state().i_ab.beta.abs() < 1e-6);
    // Period 2: V4 acts (opposite of V1): i_alpha falls back through zero.
    plant.advance_period(VoltageVector::V0);
    assert!(plant.state().i_ab.alpha < 0.0);
    assert_eq!(plant.state().applied_vector, VoltageVector::V0);
    assert_eq!(plant.time_s(), 150e-6);
}

fn same_bits(a: &PlantState, b: &PlantState) -> bool {
    let f = |s: &PlantState| {
        [
            s.time_s,
            s.omega_m_rad_s,
            s.theta_m_rad,
            s.i_ab.alpha,
            s.i_ab.beta,
            s.torque_em_nm,
            s.load_torque_nm,
        ]
        .map(f64::to_bits)
    };
    f(a) == f(b) && a.applied_vector == b.applied_vector
}

#[test]
fn advance_period_is_advance_ts_bit_for_bit() {
    let make = || {
        let mut p = Plant::new(PlantConfig::default());
        p.load_stand()
            .schedule(LoadEvent::Ramp {
                at_s: 0.0123,
                torque_nm: 2.0,
                rise_time_s: 0.00377,
            })
            .unwrap();
        p
    };
    let (mut a, mut b) = (make(), make());
    let mut seed = 0x1234_5678_u64;
    for _ in 0..6000 {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        let v = VoltageVector::ALL[(seed >> 61) as usize];
        a.advance_period(v);
        b.advance(TS, v);
        assert!(same_bits(&a.state(), &b.state()));
        assert_eq!(a.sample(), b.sample());
    }
    assert!(a.state().omega_m_rad_s.abs() > 0.0);
}

/// A free-running emulator advances by arbitrary spans: any split of a span
/// with a constant vector gives the same trajectory to integration accuracy.
#[test]
fn split_advances_agree_with_whole_periods() {
    let mut one = Plant::new(PlantConfig::default().ideal_sensors());
    let mut many = Plant::new(PlantConfig::default().ideal_sensors());
    one.advance_period(VoltageVector::V2);
    many.advance_period(VoltageVector::V2);
    one.advance(40.0 * TS, VoltageVector::V2);
    for _ in 0..160 {
        many.advance(TS / 4.0, VoltageVector::V2);
    }
    let (a, b) = (one.state(), many.state());
    assert_eq!(a.time_s, b.time_s);
    // 25 us sub-steps against 12.5 us ones through a 40-period full-voltage
    // start: RK4's error there is 5e-11 A and 4e-9 rad/s.
    assert!((a.i_ab.alpha - b.i_ab.alpha).abs() < 1e-9);
    assert!((a.omega_m_rad_s - b.omega_m_rad_s).abs() < 1e-7);
}

/// No magnet flux: no torque and no back-EMF, so with B = 0 the speed only
/// sees the load: `w(t) = w0 - (1/J) * integral of TL`. RK4 is exact for a
/// load linear in time, so the only way to hit this to 1e-12 is to split
/// the integration at the load's own instants.
fn mechanical_only() -> Plant {
    let motor = MotorParams {
        psi_r_wb: 0.0,
        b_nm_s_rad: 0.0,
        ..MotorParams::PAPER_TABLE1
    };
    let mut p = Plant::new(
        PlantConfig {
            motor,
            ..PlantConfig::default()
        }
        .ideal_sensors(),
    );
    p.load_stand()
        .set_characteristic(LoadCharacteristic::Constant)
        .unwrap();
    p.set_operating_point(100.0, Dq::default()).unwrap();
    p
}

#[test]
fn a_load_step_lands_mid_period() {
    let j = MotorParams::PAPER_TABLE1.j_kg_m2;
    for offset in [0.0, 1e-9, 17e-6, 49.999e-6] {
        let mut p = mechanical_only();
        let at = 10.0 * TS + offset;
        p.load_stand()
            .schedule(LoadEvent::Step {
                at_s: at,
                torque_nm: 2.0,
            })
            .unwrap();
        for k in 1..=20 {
            p.advance_period(VoltageVector::V0);
            let t = k as f64 * TS;
            let want = 100.0 - 2.0 / j * (t - at).max(0.0);
            let got = p.state().omega_m_rad_s;
            assert!(
                (got - want).abs() < 1e-9,
                "offset {offset}, k {k}: {got} vs {want}"
            );
            let on = t >= at;
            assert_eq!(p.state().load_torque_nm, if on { 2.0 } else { 0.0 });
            assert_eq!(
                p.load_stand().measured_torque_nm(),
                if on { 2.0 } else { 0.0 }
            );
        }
    }
}

#[test]
fn a_load_ramp_follows_its_own_clock() {
    let j = MotorParams::PAPER_TABLE1.j_kg_m2;
    let (at, rise, tl) = (10.0 * TS + 17e-6, 123e-6, 2.0);
    let area = |t: f64| {
        let s = (t - at).max(0.0);
        if s < rise {
            tl * s * s / (2.0 * rise)
        } else {
            tl * (rise / 2.0 + s - rise)
        }
    };
    let mut p = mechanical_only();
    p.load_stand()
        .schedule(LoadEvent::Ramp {
            at_s: at,
            torque_nm: tl,
            rise_time_s: rise,
        })
        .unwrap();
    for k in 1..=20 {
        p.advance_period(VoltageVector::V0);
        let t = k as f64 * TS;
        let want = 100.0 - area(t) / j;
        let got = p.state().omega_m_rad_s;
        assert!((got - want).abs() < 1e-9, "k {k}: {got} vs {want}");
        let cmd = tl * ((t - at) / rise).clamp(0.0, 1.0);
        assert!((p.state().load_command_nm - cmd).abs() < 1e-12);
    }
}

#[test]
fn an_immediate_target_starts_at_the_present_boundary() {
    let j = MotorParams::PAPER_TABLE1.j_kg_m2;
    let mut p = mechanical_only();
    for _ in 0..5 {
        p.advance_period(VoltageVector::V0);
    }
    p.load_stand().set_target(1.0, 2.0 * TS).unwrap();
    p.advance_period(VoltageVector::V0);
    p.advance_period(VoltageVector::V0);
    // Ramp to 1 N m over two periods: area = 1 N m * Ts.
    assert!((p.state().omega_m_rad_s - (100.0 - TS / j)).abs() < 1e-9);
    p.load_stand().set_target(0.0, 0.0).unwrap();
    p.advance_period(VoltageVector::V0);
    assert!((p.state().omega_m_rad_s - (100.0 - TS / j)).abs() < 1e-9);
}

#[test]
fn the_brake_holds_but_never_drives_backwards() {
    // At standstill the brake gives no torque at all.
    let mut p = Plant::new(PlantConfig::default().ideal_sensors());
    p.load_stand().set_target(2.0, 0.0).unwrap();
    for _ in 0..2000 {
        p.advance_period(VoltageVector::V0);
    }
    assert_eq!(p.state().omega_m_rad_s, 0.0);
    // Spinning down: it stops the rotor and never reverses it. (No magnet
    // here: a shorted PMSM's decaying stator current could itself nudge a
    // rotor at rest, which is physics, but not the brake's.)
    let motor = MotorParams {
        psi_r_wb: 0.0,
        ..MotorParams::PAPER_TABLE1
    };
    let mut p = Plant::new(
        PlantConfig {
            motor,
            ..PlantConfig::default()
        }
        .ideal_sensors(),
    );
    p.set_operating_point(10.0, Dq::default()).unwrap();
    p.load_stand().set_target(2.0, 0.0).unwrap();
    for _ in 0..4000 {
        p.advance_period(VoltageVector::V0);
        assert!(p.state().omega_m_rad_s >= 0.0);
    }
    assert!(p.state().omega_m_rad_s < 1e-3);
    // A constant load (an active dynamometer) does reverse it.
    let mut p = Plant::new(PlantConfig::default().ideal_sensors());
    p.load_stand()
        .set_characteristic(LoadCharacteristic::Constant)
        .unwrap();
    p.load_stand().set_target(2.0, 0.0).unwrap();
    for _ in 0..200 {
        p.advance_period(VoltageVector::V0);
    }
    assert!(p.state().omega_m_rad_s < -1.0);
}

#[test]
fn refused_time_steps_change_nothing() {
    let mut p = Plant::new(PlantConfig::default());
    p.advance_period(VoltageVector::V1);
    p.advance_period(VoltageVector::V2);
    let before = p.state();
    for dt in [f64::NAN, -1e-6, f64::INFINITY, 2.0] {
        assert!(p.try_advance(dt, VoltageVector::V5).is_err());
        p.advance(dt, VoltageVector::V5);
        assert!(same_bits(&before, &p.state()));
    }
    // dt = 0 only latches.
    p.try_advance(0.0, VoltageVector::V5).unwrap();
    assert_eq!(p.state().applied_vector, VoltageVector::V5);
    assert_eq!(p.time_s(), before.time_s);
}
