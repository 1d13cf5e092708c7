//! Sensor models: 17-bit encoder and 1 mA current grid.

use core::f64::consts::PI;

use pmsm_core::scaling::{self, ENCODER_COUNTS_PER_REV};
use pmsm_core::{Dq, VoltageVector};
use pmsm_plant::{CurrentSensorModel, EncoderModel, Plant, PlantConfig, PlantError};

#[test]
fn encoder_reports_the_line_it_has_passed() {
    let lsb = 2.0 * PI / ENCODER_COUNTS_PER_REV as f64;
    let mut plant = Plant::new(PlantConfig {
        initial_theta_m_rad: 1.234_567,
        ..PlantConfig::default()
    });
    plant.set_operating_point(37.3, Dq::new(0.3, 1.1)).unwrap();
    for k in 0..3000 {
        plant.advance_period(VoltageVector::active_wrapping(k / 7));
        let truth = plant.state().theta_m_rad;
        let seen = plant.sample().theta_m_rad;
        let counts = scaling::angle_to_counts(seen);
        assert_eq!(scaling::counts_to_angle_rad(counts), seen, "on the grid");
        let behind = truth - seen;
        let behind = if behind < -PI {
            behind + 2.0 * PI
        } else {
            behind
        };
        assert!((0.0..lsb * (1.0 + 1e-9)).contains(&behind), "{behind}");
    }
}

#[test]
fn currents_are_on_the_milliampere_grid() {
    let mut plant = Plant::new(PlantConfig::default());
    plant
        .set_operating_point(50.0, Dq::new(-0.77, 2.345_678))
        .unwrap();
    for k in 0..2000 {
        plant.advance_period(VoltageVector::active_wrapping(k / 11));
        let s = plant.sample();
        let truth = plant.state().i_ab;
        let (ia, ib, _) = pmsm_core::frames::inverse_clarke(truth);
        for (seen, true_a) in [(s.i_a_a, ia), (s.i_b_a, ib)] {
            let raw = scaling::current_to_raw(seen);
            assert_eq!(scaling::current_from_raw(raw), seen);
            assert!(
                (seen - true_a).abs() <= 0.5e-3 + 1e-12,
                "{seen} vs {true_a}"
            );
        }
        assert_eq!(s.dc_bus_v, 311.0);
    }
}

#[test]
fn sensors_saturate_and_the_bus_reads_on_its_grid() {
    let mut plant = Plant::new(PlantConfig {
        dc_bus_v: 300.04,
        ..PlantConfig::default()
    });
    plant.set_operating_point(0.0, Dq::new(50.0, 0.0)).unwrap();
    let s = plant.sample();
    assert_eq!(s.i_a_a, scaling::current_from_raw(i16::MAX));
    assert_eq!(s.dc_bus_v, 300.0);
}

#[test]
fn ideal_sensors_report_the_truth() {
    let cfg = PlantConfig {
        encoder: EncoderModel::Ideal,
        current_sensor: CurrentSensorModel::Ideal,
        initial_theta_m_rad: -0.5,
        dc_bus_v: 300.04,
        ..PlantConfig::default()
    };
    let mut plant = Plant::new(cfg);
    plant
        .set_operating_point(10.0, Dq::new(0.1234567, 0.0))
        .unwrap();
    plant.advance_period(VoltageVector::V0);
    let (s, t) = (plant.sample(), plant.state());
    assert_eq!(s.theta_m_rad, t.theta_m_rad);
    assert!((s.i_a_a - t.i_ab.alpha).abs() < 1e-15);
    assert_eq!(s.dc_bus_v, 300.04);
}

#[test]
fn invalid_configurations_are_typed_errors() {
    let bad = PlantConfig {
        substeps_per_period: 0,
        ..PlantConfig::default()
    };
    assert_eq!(Plant::try_new(bad).unwrap_err(), PlantError::Substeps(0));
    let bad = PlantConfig {
        initial_theta_m_rad: f64::NAN,
        ..PlantConfig::default()
    };
    assert!(Plant::try_new(bad).is_err());
    let mut plant = Plant::new(PlantConfig::default());
    assert!(plant.set_operating_point(f64::NAN, Dq::default()).is_err());
    assert!(plant
        .set_operating_point(1.0, Dq::new(0.0, f64::INFINITY))
        .is_err());
    assert_eq!(plant.state().omega_m_rad_s, 0.0);
}

#[test]
fn the_raw_sample_is_the_wire_scaling_of_the_sample_for_every_sensor_model() {
    // The emulated drive sends the plant's own counts instead of quantising
    // its sample a second time: the two must agree bit for bit.
    for (encoder, current_sensor) in [
        (EncoderModel::Quantised17, CurrentSensorModel::Quantised1mA),
        (EncoderModel::Ideal, CurrentSensorModel::Ideal),
        (EncoderModel::Quantised17, CurrentSensorModel::Ideal),
        (EncoderModel::Ideal, CurrentSensorModel::Quantised1mA),
    ] {
        let mut plant = Plant::new(PlantConfig {
            encoder,
            current_sensor,
            initial_theta_m_rad: 2.5,
            ..PlantConfig::default()
        });
        plant
            .set_operating_point(120.0, Dq::new(-0.4, 3.3))
            .unwrap();
        for k in 0..4000 {
            plant.advance_period(VoltageVector::active_wrapping(k / 3));
            let (sample, raw) = plant.sample_with_raw();
            assert_eq!(sample, plant.sample());
            assert_eq!(
                raw,
                pmsm_core::RawSample::of(&sample),
                "{encoder:?} {current_sensor:?} k {k}"
            );
        }
    }
}
