//! Fixed-point scalings of the sensor values that cross the bus.
//!
//! The plant's sensor models quantise with exactly these functions, and the
//! protocol decodes with them, so a measurement survives a trip through a
//! frame bit for bit and a run over the bus reproduces an in-process run.

use core::f64::consts::PI;

/// Phase-current LSB: 1 mA. An `i16` spans +-32.767 A.
pub const CURRENT_LSB_A: f64 = 1e-3;
/// Encoder resolution: 17 bits per mechanical revolution.
pub const ENCODER_BITS: u32 = 17;
/// Counts per mechanical revolution.
pub const ENCODER_COUNTS_PER_REV: u32 = 1 << ENCODER_BITS;
/// DC-bus voltage LSB on the status frame: 0.1 V.
pub const DC_BUS_LSB_V: f64 = 0.1;
/// Torque LSB on the load-stand frames: 1 mN m.
pub const TORQUE_LSB_NM: f64 = 1e-3;

/// Quantise a current to its raw count, saturating at the `i16` range.
pub fn current_to_raw(current_a: f64) -> i16 {
    saturate_i16(current_a / CURRENT_LSB_A)
}

/// The current a raw count stands for.
pub fn current_from_raw(raw: i16) -> f64 {
    raw as f64 * CURRENT_LSB_A
}

/// Encoder count (0 .. 2^17) of a mechanical angle; floor, like a real
/// incremental/absolute encoder reports the line it has passed.
pub fn angle_to_counts(theta_m_rad: f64) -> u32 {
    let turns = theta_m_rad / (2.0 * PI);
    let frac = turns - libm::floor(turns);
    let counts = libm::floor(frac * ENCODER_COUNTS_PER_REV as f64);
    if counts.is_nan() || counts < 0.0 {
        return 0; // NaN lands here.
    }
    let mut c = (counts as u32).min(ENCODER_COUNTS_PER_REV - 1);
    // The two roundings above can leave a grid angle one count low; settle
    // on the count whose line is the last one at or below the angle, so that
    // `angle_to_counts(counts_to_angle_rad(c)) == c` for every count.
    let wrapped = crate::units::wrap_angle_rad(theta_m_rad);
    if c + 1 < ENCODER_COUNTS_PER_REV && counts_to_angle_rad(c + 1) <= wrapped {
        c += 1;
    } else if c > 0 && counts_to_angle_rad(c) > wrapped {
        c -= 1;
    }
    c
}

/// The mechanical angle (radians, `[0, 2 pi)`) an encoder count stands for.
pub fn counts_to_angle_rad(counts: u32) -> f64 {
    (counts % ENCODER_COUNTS_PER_REV) as f64 * (2.0 * PI / ENCODER_COUNTS_PER_REV as f64)
}

/// Quantise a torque to its raw count, saturating at the `i16` range.
pub fn torque_to_raw(torque_nm: f64) -> i16 {
    saturate_i16(torque_nm / TORQUE_LSB_NM)
}

/// The torque of a raw count, N m.
pub fn torque_from_raw(raw: i16) -> f64 {
    raw as f64 * TORQUE_LSB_NM
}

/// Quantise the DC-bus voltage (0 .. 6553.5 V).
pub fn dc_bus_to_raw(dc_bus_v: f64) -> u16 {
    let x = libm::round(dc_bus_v / DC_BUS_LSB_V);
    if x.is_nan() || x <= 0.0 {
        0
    } else if x >= u16::MAX as f64 {
        u16::MAX
    } else {
        x as u16
    }
}

/// The DC-bus voltage of a raw count, V.
pub fn dc_bus_from_raw(raw: u16) -> f64 {
    raw as f64 * DC_BUS_LSB_V
}

fn saturate_i16(x: f64) -> i16 {
    let r = libm::round(x);
    if r.is_nan() {
        0
    } else if r >= i16::MAX as f64 {
        i16::MAX
    } else if r <= i16::MIN as f64 {
        i16::MIN
    } else {
        r as i16
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn current_round_trip_is_exact_on_grid() {
        for raw in [-32768i16, -1234, 0, 1, 32767] {
            assert_eq!(current_to_raw(current_from_raw(raw)), raw);
        }
        assert_eq!(current_to_raw(100.0), i16::MAX);
        assert_eq!(current_to_raw(f64::NAN), 0);
    }

    #[test]
    fn encoder_counts() {
        assert_eq!(angle_to_counts(0.0), 0);
        assert_eq!(angle_to_counts(2.0 * PI - 1e-9), ENCODER_COUNTS_PER_REV - 1);
        assert_eq!(angle_to_counts(-1e-9), ENCODER_COUNTS_PER_REV - 1);
        assert_eq!(angle_to_counts(PI), ENCODER_COUNTS_PER_REV / 2);
        // Every grid angle maps back to its own count (a frame round trip).
        for c in 0..ENCODER_COUNTS_PER_REV {
            assert_eq!(angle_to_counts(counts_to_angle_rad(c)), c);
        }
    }
}
