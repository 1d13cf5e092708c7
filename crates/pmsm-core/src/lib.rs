//! Shared vocabulary of pmsm-hil.
//!
//! Everything both sides of the bus must agree on lives here: reference
//! frames and their transforms, the eight voltage vectors of a two-level
//! inverter, the motor parameters of the paper's Table 1, unit conversions,
//! the sample period and the fixed-point scalings of the sensors.
//!
//! Sign conventions (also in `docs/control.md`):
//! - Angles are measured from the phase-a axis, counter-clockwise positive;
//!   positive rotation runs a -> b -> c. Electrical angle = pole pairs x
//!   mechanical angle.
//! - Clarke is amplitude-invariant (a phase peak equals the space-vector
//!   length); Park rotates by +theta_e (d on the rotor magnet axis).
//! - Positive electromagnetic torque accelerates positive speed; a positive
//!   load torque opposes positive rotation: `J dw/dt = Te - TL - B w`.
//!
//! ```
//! use pmsm_core::{PhaseCurrents, VoltageVector, DEFAULT_DC_BUS_V};
//!
//! // A phase-a peak of 2 A (b and c at -1 A) lies on the alpha axis, 2 A long.
//! let i_ab = PhaseCurrents::from_two(2.0, -1.0).to_alpha_beta();
//! assert!((i_ab.magnitude() - 2.0).abs() < 1e-12);
//! // In the rotor frame at 90 degrees it is all on -q.
//! let i_dq = i_ab.to_dq(core::f64::consts::FRAC_PI_2);
//! assert!(i_dq.d.abs() < 1e-12 && (i_dq.q + 2.0).abs() < 1e-12);
//!
//! // An active vector is 2/3 of the bus long; its index is the wire code.
//! let v1 = VoltageVector::V1.alpha_beta_v(DEFAULT_DC_BUS_V);
//! assert!((v1.magnitude() - 2.0 / 3.0 * DEFAULT_DC_BUS_V).abs() < 1e-9);
//! assert_eq!(VoltageVector::from_index(VoltageVector::V1.index()), Some(VoltageVector::V1));
//! ```
#![no_std]
#![deny(missing_docs)]

pub mod frames;
pub mod motor;
pub mod sample;
pub mod scaling;
pub mod units;
pub mod vector;

pub use frames::{AlphaBeta, Dq, PhaseCurrents};
pub use motor::MotorParams;
pub use sample::{RawSample, SensorSample};
pub use vector::VoltageVector;

/// Control sample period: 20 kHz.
pub const SAMPLE_PERIOD_S: f64 = 50e-6;
/// Control sample rate in Hz.
pub const SAMPLE_RATE_HZ: f64 = 20_000.0;
/// Default DC-bus voltage: a single-phase diode rectifier on 220 V mains
/// (220 * sqrt(2) = 311 V), as on the paper's rig.
pub const DEFAULT_DC_BUS_V: f64 = 311.0;
