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
