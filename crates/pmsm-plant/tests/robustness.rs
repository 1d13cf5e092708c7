//! No NaN for any finite input sequence.

use pmsm_core::{Dq, VoltageVector};
use pmsm_plant::{LoadCharacteristic, LoadEvent, Plant, PlantConfig, PlantState};
use proptest::prelude::*;

fn finite(s: &PlantState) -> bool {
    [
        s.time_s,
        s.omega_m_rad_s,
        s.theta_m_rad,
        s.theta_e_rad,
        s.i_d_a,
        s.i_q_a,
        s.psi_s_wb,
        s.torque_em_nm,
        s.load_torque_nm,
        s.load_command_nm,
    ]
    .iter()
    .all(|x| x.is_finite())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn no_nan_for_any_vector_sequence(
        vectors in prop::collection::vec(0u8..8, 1..400),
        steps in prop::collection::vec(prop_oneof![Just(50e-6), 0.0..2e-4f64], 1..400),
        dc_bus_v in 0.0..600.0f64,
        omega in -600.0..600.0f64,
        i_d in -30.0..30.0f64,
        i_q in -30.0..30.0f64,
        load_at in 0.0..0.02f64,
        load_nm in -10.0..10.0f64,
        rise in 0.0..0.005f64,
        constant_load in any::<bool>(),
        substeps in 1u32..16,
    ) {
        let mut plant = Plant::new(PlantConfig {
            dc_bus_v,
            substeps_per_period: substeps,
            ..PlantConfig::default()
        });
        plant.set_operating_point(omega, Dq::new(i_d, i_q)).unwrap();
        if constant_load {
            plant.load_stand().set_characteristic(LoadCharacteristic::Constant).unwrap();
        }
        plant.load_stand().schedule(LoadEvent::Ramp { at_s: load_at, torque_nm: load_nm, rise_time_s: rise }).unwrap();
        for (k, v) in vectors.iter().enumerate() {
            let v = VoltageVector::from_index(*v).unwrap();
            plant.advance(steps[k % steps.len()], v);
            let s = plant.state();
            prop_assert!(finite(&s), "{:?}", s);
            let m = plant.sample();
            prop_assert!(m.i_a_a.is_finite() && m.i_b_a.is_finite() && m.theta_m_rad.is_finite());
            prop_assert!((0.0..2.0 * std::f64::consts::PI).contains(&m.theta_m_rad));
        }
    }
}

/// The rated 30 N m brake on a rotor at rest is the stiffest the stand gets
/// (2.2e5 1/s inside its 1 rad/s band): one sub-step per period would be
/// unstable there, so the plant shortens its sub-steps and the brake holds
/// the rotor inside the band, as a brake does.
#[test]
fn rated_brake_at_standstill_holds_with_one_substep() {
    let mut plant = Plant::new(PlantConfig {
        substeps_per_period: 1,
        ..PlantConfig::default()
    });
    plant.set_operating_point(0.5, Dq::new(0.0, 0.0)).unwrap();
    plant.load_stand().set_target(30.0, 0.0).unwrap();
    for _ in 0..2000 {
        plant.advance_period(VoltageVector::V0);
        let s = plant.state();
        assert!(finite(&s), "{s:?}");
        assert!(s.omega_m_rad_s.abs() <= 0.5 + 1e-9, "{}", s.omega_m_rad_s);
    }
}
