//! Typed errors. A rejected call changes nothing.

use thiserror::Error;

/// Why a plant configuration or a plant call was refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PlantError {
    /// A physical parameter is not finite or out of its range.
    #[error("parameter `{name}` = {value} is out of range ({range})")]
    OutOfRange {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The range it must lie in.
        range: &'static str,
    },
    /// `substeps_per_period` must be in `1..=MAX_SUBSTEPS_PER_PERIOD`.
    #[error("substeps_per_period = {0} is out of range 1..={max}", max = crate::config::MAX_SUBSTEPS_PER_PERIOD)]
    Substeps(u32),
    /// The plant clock would pass its maximum (`MAX_TIME_S`).
    #[error("the plant clock would pass its maximum")]
    ClockOverflow,
}

/// Why a load-stand command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LoadError {
    #[error("load torque {0} N m is not finite or exceeds the stand's rating")]
    /// The torque is not finite or beyond the stand's rating.
    Torque(f64),
    #[error("command time {0} s is not finite, negative or too far ahead")]
    /// The instant is not finite, negative, or past the plant clock's range.
    Time(f64),
    #[error("rise time {0} s is not finite, negative or too long")]
    /// The rise time is not finite, negative or too long.
    RiseTime(f64),
    #[error("zero-speed band {0} rad/s must be finite and positive")]
    /// The brake's zero-speed band is not finite and positive.
    Band(f64),
    #[error("the load schedule is full")]
    /// `LOAD_SCHEDULE_CAPACITY` events are already waiting.
    ScheduleFull,
}

/// Why a physical-limit computation was refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LimitsError {
    #[error("argument `{name}` = {value} is out of range ({range})")]
    /// An argument is not finite or out of its range.
    OutOfRange {
        /// The argument.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The range it must lie in.
        range: &'static str,
    },
    /// The motor parameters are not physical.
    #[error("motor parameters: {0}")]
    Motor(PlantError),
    /// The torque limit does not exceed the load plus friction: the speed
    /// never recovers, so there is no finite drop.
    #[error("torque limit {limit_nm} N m does not exceed load plus friction {needed_nm} N m")]
    TorqueBelowLoad {
        /// The torque limit.
        limit_nm: f64,
        /// Load plus friction at the speed.
        needed_nm: f64,
    },
    /// The bus voltage cannot hold (or reach) this speed.
    #[error("speed {speed_rad_s} rad/s is not reachable on this DC bus")]
    SpeedUnreachable {
        /// The speed asked for.
        speed_rad_s: f64,
    },
}
