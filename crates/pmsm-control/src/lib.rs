//! Control math of the pmsm-hil drive.
//!
//! Everything the controller side runs once per 50 us sample: the stator-flux
//! observer, torque estimate, hysteresis comparators, sector and switching
//! table of direct torque control ([`dtc`]); the speed estimator from the
//! encoder ([`speed_est`]); the finite-time disturbance observer ([`ftdo`]);
//! the speed controllers ([`speed`]: PI, P+ESO, FTC+FTDO, FTC+FTDO+, chosen
//! by name with [`ControllerKind`]) and the whole
//! per-sample controller ([`drive`]).
//!
//! No I/O, no allocation, no locks in any `step`. Units are in the names;
//! speeds are mechanical rad/s unless the name says `_e_`. The equations,
//! sign conventions and choices are written up in `docs/control.md`.
//!
//! ```
//! use pmsm_control::pmsm_core::{MotorParams, SensorSample, DEFAULT_DC_BUS_V, SAMPLE_PERIOD_S};
//! use pmsm_control::{
//!     ControllerKind, DriveConfig, DriveController, SpeedGains, SpeedReference, TorqueLimit,
//! };
//!
//! // A speed controller by name, with the tuned gains and the 4 N m limit.
//! let kind: ControllerKind = "ftc-ftdo".parse()?;
//! let motor = MotorParams::PAPER_TABLE1;
//! let speed = SpeedGains::default().build(kind, &motor, SAMPLE_PERIOD_S, TorqueLimit::PROJECT)?;
//! let mut drive = DriveController::new(DriveConfig::default(), speed)?;
//!
//! // One sample at standstill, asked for 1000 rpm: full torque forward.
//! let at_rest = SensorSample { i_a_a: 0.0, i_b_a: 0.0, theta_m_rad: 0.0, dc_bus_v: DEFAULT_DC_BUS_V };
//! let reference = SpeedReference { omega_ref_rad_s: 104.72, omega_ref_dot_rad_s2: 0.0 };
//! let out = drive.step(&at_rest, &reference);
//! assert_eq!(out.torque_ref_nm, TorqueLimit::PROJECT.max_nm);
//! assert!((1..=6).contains(&out.sector));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![no_std]
#![deny(missing_docs)]

#[cfg(test)]
extern crate std;

pub use pmsm_core;

pub mod delay;
pub mod drive;
pub mod dtc;
pub mod error;
pub mod flux;
mod fpow;
pub mod ftdo;
pub mod hysteresis;
mod limits;
pub mod reference;
pub mod sector;
pub mod speed;
pub mod speed_est;
pub mod switching;
pub mod torque;
mod trig;

#[cfg(test)]
mod toy_plant;

pub use delay::ActuationDelay;
pub use drive::{DriveConfig, DriveController, DriveOutput, SpeedReference};
pub use dtc::{Dtc, DtcConfig, DtcOutput, FluxReference};
pub use error::{ConfigError, InputError};
pub use flux::{FluxObserver, RotorPhasor};
pub use ftdo::{Ftdo, FtdoConfig, FtdoDiscretisation};
pub use hysteresis::{FluxComparator, TorqueComparator, TorqueDemand};
pub use reference::{ReferenceShaper, ReferenceShaperConfig};
pub use sector::{sector_of, sector_of_flux};
pub use speed::{
    AnySpeedController, ControllerKind, FtcFtdo, FtcFtdoConfig, FtcFtdoPlus, FtcFtdoPlusConfig,
    Handover, PEso, PEsoConfig, Pi, PiConfig, SpeedController, SpeedGains, SpeedLoopInput,
    TorqueLimit, UnknownController,
};
pub use speed_est::SpeedEstimator;
pub use switching::{switching_table, switching_table_after};
pub use torque::estimate_torque_nm;
