//! What the plant-period benches advance: a spinning, loaded plant on the
//! default configuration, driven by a rotating vector pattern. Shared by
//! this crate's `plant_period` bench and pmsm-experiment's `periods` group
//! (included there by path), so both time the same work.
#![allow(dead_code)]

use pmsm_core::VoltageVector;
use pmsm_plant::{LoadEvent, Plant, PlantConfig};

/// A plant at 104.7 rad/s (1000 rpm) and 4 A of q current, a 2 N m load
/// step 1 ms in.
pub fn running_plant() -> Plant {
    let mut plant = Plant::new(PlantConfig::default());
    plant
        .set_operating_point(104.7, pmsm_core::Dq::new(0.0, 4.0))
        .expect("valid operating point");
    plant
        .load_stand()
        .schedule(LoadEvent::Step {
            at_s: 1e-3,
            torque_nm: 2.0,
        })
        .expect("valid load");
    plant
}

/// The vector of period `k`: each of the eight in turn.
pub fn next_vector(k: u64) -> VoltageVector {
    VoltageVector::ALL[(k % 8) as usize]
}
