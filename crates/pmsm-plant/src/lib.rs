//! The plant of pmsm-hil: a surface PMSM, an ideal two-level inverter, the
//! drive's sensors and a load stand, plus the physical limits that follow
//! from that model ([`limits`]).
//!
//! One [`Plant`] is what the emulated drive runs, offline and behind the CAN
//! protocol. Per period: [`Plant::sample`] at the boundary, the controller
//! computes a vector, [`Plant::advance_period`] integrates the period with
//! the vector latched one call earlier (the one-sample delay, see
//! [`plant`]) and latches the new one.
//!
//! Model summary (details in each module):
//! - motor: `Ld = Lq = Ls`, sinusoidal back-EMF, linear magnetics, viscous
//!   friction `B`, electrical and mechanical dynamics coupled, RK4 with
//!   `substeps_per_period` sub-steps, split at every load instant;
//! - inverter: `VoltageVector::alpha_beta_v(dc_bus_v)` held a whole period,
//!   stiff bus, no dead time, no device drops; or the gates off
//!   ([`InverterCommand::GatesOff`], pulse inhibit): ideal free-wheeling
//!   diodes, so the current decays to zero and the motor coasts, below the
//!   speed where the line-to-line back-EMF reaches the bus ([`inverter`]);
//! - sensors: 17-bit encoder and 1 mA current grid by default, the same
//!   scalings the protocol uses, sampled without delay or noise;
//! - load: powder brake opposing rotation with a 1 rad/s zero-speed band
//!   (or a constant torque), commanded by steps and ramps.
//!
//! The per-period path allocates nothing, locks nothing and logs nothing.
//!
//! ```
//! use pmsm_core::VoltageVector;
//! use pmsm_plant::{LoadEvent, Plant, PlantConfig};
//!
//! let mut plant = Plant::new(PlantConfig::default());
//! plant.load_stand().schedule(LoadEvent::Step { at_s: 0.3, torque_nm: 2.0 })?;
//! for _ in 0..20 {
//!     let sample = plant.sample(); // sensors at t_k
//!     // A controller decides v_k from the sample; here: V2 (60 degrees
//!     // ahead of the magnet at angle 0) while the rotor is near its start.
//!     let v_k = if sample.theta_m_rad < 0.5 { VoltageVector::V2 } else { VoltageVector::V0 };
//!     plant.advance_period(v_k); // integrates [t_k, t_k+1] under v_{k-1}, latches v_k
//! }
//! assert!(plant.state().omega_m_rad_s > 0.0);
//! assert!((plant.time_s() - 20.0 * pmsm_core::SAMPLE_PERIOD_S).abs() < 1e-12);
//! # Ok::<(), pmsm_plant::LoadError>(())
//! ```
#![deny(missing_docs)]

mod clock;
pub mod config;
mod dynamics;
pub mod error;
pub mod inverter;
pub mod limits;
pub mod load;
pub mod plant;

pub use clock::{time_s_to_ps, MAX_TIME_S};
pub use config::{CurrentSensorModel, EncoderModel, PlantConfig, MAX_SUBSTEPS_PER_PERIOD};
pub use error::{LimitsError, LoadError, PlantError};
pub use inverter::{gates_off_limit_speed_rad_s, InverterCommand};
pub use load::{LoadCharacteristic, LoadEvent, LoadStand};
pub use plant::{Plant, PlantState, MAX_ADVANCE_S};
