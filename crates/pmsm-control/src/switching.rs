//! The classic DTC switching table (Takahashi/Noguchi).
//!
//! With the stator flux in sector k (centred on Vk), the vectors Vk+-1 and
//! Vk+-2 move the flux tip roughly tangentially: the ones ahead of the flux
//! (k+1, k+2) advance it and raise the load angle, so torque; the ones
//! behind (k-1, k-2) pull it back and lower torque. k+-1 lengthen the flux,
//! k+-2 shorten it. For a PMSM "torque down" uses the reverse active
//! vectors: a zero vector only lets the rotor catch up with a parked stator
//! flux, which at low speed barely lowers torque (see docs/control.md).

use crate::hysteresis::TorqueDemand;
use pmsm_core::VoltageVector;

/// The table's vector for sector 1..=6 (other values are taken modulo 6,
/// so 0 acts as 6). `Hold` gives V0; use [`switching_table_after`] to pick
/// the zero vector that costs the fewest switch transitions.
#[inline]
pub fn switching_table(sector: u8, flux_up: bool, torque: TorqueDemand) -> VoltageVector {
    let k = sector as i32;
    match (torque, flux_up) {
        (TorqueDemand::Increase, true) => VoltageVector::active_wrapping(k + 1),
        (TorqueDemand::Increase, false) => VoltageVector::active_wrapping(k + 2),
        (TorqueDemand::Decrease, true) => VoltageVector::active_wrapping(k - 1),
        (TorqueDemand::Decrease, false) => VoltageVector::active_wrapping(k - 2),
        (TorqueDemand::Hold, _) => VoltageVector::V0,
    }
}

/// As [`switching_table`], but `Hold` picks the zero vector nearest to
/// `previous` in switch transitions: V0 after a vector with at most one
/// upper switch on (V0, V1, V3, V5), V7 after one with two or three.
#[inline]
pub fn switching_table_after(
    previous: VoltageVector,
    sector: u8,
    flux_up: bool,
    torque: TorqueDemand,
) -> VoltageVector {
    match torque {
        TorqueDemand::Hold => nearest_zero_vector(previous),
        _ => switching_table(sector, flux_up, torque),
    }
}

/// The zero vector reachable from `previous` with the fewest switchings.
#[inline]
pub fn nearest_zero_vector(previous: VoltageVector) -> VoltageVector {
    let upper_on = previous.switch_states().iter().filter(|s| **s).count();
    if upper_on >= 2 {
        VoltageVector::V7
    } else {
        VoltageVector::V0
    }
}

/// Number of inverter legs that change state between two vectors.
pub fn transitions(from: VoltageVector, to: VoltageVector) -> u32 {
    let a = from.switch_states();
    let b = to.switch_states();
    a.iter().zip(b.iter()).filter(|(x, y)| x != y).count() as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_core::VoltageVector::*;
    use TorqueDemand::*;

    /// The textbook table written out literally, row by row.
    const TEXTBOOK: [[VoltageVector; 4]; 6] = [
        // [flux up & T up, flux down & T up, flux up & T down, flux down & T down]
        [V2, V3, V6, V5], // sector 1
        [V3, V4, V1, V6], // sector 2
        [V4, V5, V2, V1], // sector 3
        [V5, V6, V3, V2], // sector 4
        [V6, V1, V4, V3], // sector 5
        [V1, V2, V5, V4], // sector 6
    ];

    #[test]
    fn textbook_vector_in_every_sector_for_every_demand() {
        for sector in 1..=6u8 {
            let row = TEXTBOOK[sector as usize - 1];
            assert_eq!(switching_table(sector, true, Increase), row[0]);
            assert_eq!(switching_table(sector, false, Increase), row[1]);
            assert_eq!(switching_table(sector, true, Decrease), row[2]);
            assert_eq!(switching_table(sector, false, Decrease), row[3]);
            for flux_up in [true, false] {
                assert!(switching_table(sector, flux_up, Hold).is_zero());
            }
        }
        // Out-of-range sectors wrap instead of panicking.
        assert_eq!(
            switching_table(0, true, Increase),
            switching_table(6, true, Increase)
        );
        assert_eq!(
            switching_table(7, false, Decrease),
            switching_table(1, false, Decrease)
        );
        assert!(!switching_table(255, true, Increase).is_zero());
    }

    #[test]
    fn hold_picks_the_cheaper_zero_vector() {
        for prev in VoltageVector::ALL {
            let z = switching_table_after(prev, 3, true, Hold);
            assert!(z.is_zero());
            let other = if z == V0 { V7 } else { V0 };
            assert!(transitions(prev, z) <= transitions(prev, other), "{prev:?}");
            assert!(transitions(prev, z) <= 1, "{prev:?}");
        }
        assert_eq!(switching_table_after(V3, 2, true, Increase), V3);
    }
}
