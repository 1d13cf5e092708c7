//! The load stand: a magnetic powder brake with a torque sensor.
//!
//! The stand follows a commanded torque profile made of steps and linear
//! ramps. Its events are either scheduled ahead ([`LoadEvent`], e.g. the
//! scenario's 2 N m step at 0.3 s) or set immediately
//! ([`LoadStand::set_target`], what the CAN load frame does). An event that
//! falls inside a period takes effect at its own instant: the plant splits
//! its integration there, so a load can land anywhere in the switching cycle.
//!
//! How the commanded torque reaches the shaft is the [`LoadCharacteristic`].
//! The default is the powder brake: its torque opposes rotation and fades
//! linearly to zero inside a small zero-speed band, so a brake never drives
//! the rotor backwards at standstill (a brake dissipates, it cannot
//! motor). Outside the band (|w| >= 1 rad/s, about 10 rpm by default) it is
//! exactly the commanded torque, which is where every experiment runs.

use pmsm_core::scaling;

use crate::clock::{ps_to_s, s_to_ps, span_s, MAX_TIME_S};
use crate::error::LoadError;

/// Rating of the stand: commands above this magnitude are refused.
pub const MAX_LOAD_TORQUE_NM: f64 = 30.0;
/// Longest accepted ramp.
pub const MAX_RISE_TIME_S: f64 = 100.0;
/// Events that can wait in the schedule at once (fixed storage: the
/// real-time path never allocates).
pub const LOAD_SCHEDULE_CAPACITY: usize = 16;
/// Default half-width of the brake's zero-speed band.
pub const DEFAULT_BRAKE_BAND_RAD_S: f64 = 1.0;

/// One event of the load profile: a scheduled change of the commanded load
/// torque (the CAN frame that commands the stand is
/// `pmsm_protocol::LoadCommand`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum LoadEvent {
    /// Jump to `torque_nm` at `at_s`.
    Step {
        /// When, s of plant time.
        at_s: f64,
        /// The new commanded torque.
        torque_nm: f64,
    },
    /// Move linearly from the value in force at `at_s` to `torque_nm`,
    /// reaching it at `at_s + rise_time_s`.
    Ramp {
        /// When the ramp starts, s of plant time.
        at_s: f64,
        /// The torque at its end.
        torque_nm: f64,
        /// Its length.
        rise_time_s: f64,
    },
}

/// How the commanded torque becomes shaft torque.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum LoadCharacteristic {
    /// `TL = T_cmd` whatever the speed (an active dynamometer): at standstill
    /// a positive load turns the rotor backwards.
    Constant,
    /// Powder brake: `TL = |T_cmd| * clamp(w / band, -1, 1)`. It opposes the
    /// rotation, is exact outside `|w| < band`, and is zero at standstill.
    /// The slope inside the band is stiff (`|T_cmd| / (J band)`, 1.5e4 1/s
    /// for 2 N m and 1 rad/s on Table 1; 2.2e5 1/s at the rated 30 N m):
    /// the plant shortens its sub-steps near the band to stay well inside
    /// RK4's stability limit.
    Brake {
        /// Half-width of the band where the torque fades to zero.
        zero_speed_band_rad_s: f64,
    },
}

impl Default for LoadCharacteristic {
    fn default() -> Self {
        LoadCharacteristic::Brake {
            zero_speed_band_rad_s: DEFAULT_BRAKE_BAND_RAD_S,
        }
    }
}

impl LoadCharacteristic {
    /// Shaft load torque for a commanded torque at a mechanical speed.
    pub fn shaft_torque_nm(self, commanded_nm: f64, omega_m_rad_s: f64) -> f64 {
        match self {
            LoadCharacteristic::Constant => commanded_nm,
            LoadCharacteristic::Brake {
                zero_speed_band_rad_s,
            } => commanded_nm.abs() * (omega_m_rad_s / zero_speed_band_rad_s).clamp(-1.0, 1.0),
        }
    }
}

/// The profile segment in force: a ramp from `from_nm` to `to_nm` that
/// started at `start_ps` and lasts `rise_ps` (0 = a step).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    from_nm: f64,
    to_nm: f64,
    start_ps: u64,
    rise_ps: u64,
}

impl Segment {
    fn commanded_nm(&self, since_start_s: f64) -> f64 {
        if self.rise_ps == 0 {
            return self.to_nm;
        }
        let rise_s = self.rise_ps as f64 / crate::clock::PS_PER_S;
        let frac = (since_start_s / rise_s).clamp(0.0, 1.0);
        self.from_nm + (self.to_nm - self.from_nm) * frac
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Pending {
    at_ps: u64,
    torque_nm: f64,
    rise_ps: u64,
}

/// The load stand of one plant; reach it through `Plant::load_stand`.
#[derive(Debug, Clone)]
pub struct LoadStand {
    characteristic: LoadCharacteristic,
    now_ps: u64,
    segment: Segment,
    pending: [Pending; LOAD_SCHEDULE_CAPACITY],
    pending_len: usize,
    shaft_torque_nm: f64,
}

impl Default for LoadStand {
    fn default() -> Self {
        Self::new()
    }
}

impl LoadStand {
    /// An unloaded stand with the default brake characteristic.
    pub fn new() -> Self {
        Self {
            characteristic: LoadCharacteristic::default(),
            now_ps: 0,
            segment: Segment {
                from_nm: 0.0,
                to_nm: 0.0,
                start_ps: 0,
                rise_ps: 0,
            },
            pending: [Pending::default(); LOAD_SCHEDULE_CAPACITY],
            pending_len: 0,
            shaft_torque_nm: 0.0,
        }
    }

    /// Schedule an event. One whose instant is already past takes effect
    /// now. Events at the same instant apply in the order given.
    pub fn schedule(&mut self, event: LoadEvent) -> Result<(), LoadError> {
        let (at_s, torque_nm, rise_time_s) = match event {
            LoadEvent::Step { at_s, torque_nm } => (at_s, torque_nm, 0.0),
            LoadEvent::Ramp {
                at_s,
                torque_nm,
                rise_time_s,
            } => (at_s, torque_nm, rise_time_s),
        };
        let at_ps = s_to_ps(at_s).ok_or(LoadError::Time(at_s))?;
        self.schedule_at_ps(at_ps, torque_nm, rise_time_s)
    }

    /// [`LoadStand::schedule`] at an instant of the plant clock in integer
    /// picoseconds ([`crate::time_s_to_ps`] of the instant `schedule` would
    /// take): a receiver that knows the instant as a period boundary plus an
    /// offset places it exactly where the scheduled event lands, with no
    /// rounding of its own. A ramp when `rise_time_s > 0`.
    pub fn schedule_at_ps(
        &mut self,
        at_ps: u64,
        torque_nm: f64,
        rise_time_s: f64,
    ) -> Result<(), LoadError> {
        if ps_to_s(at_ps) > MAX_TIME_S {
            return Err(LoadError::Time(ps_to_s(at_ps)));
        }
        let pending = Pending {
            at_ps,
            torque_nm: check_torque(torque_nm)?,
            rise_ps: rise_to_ps(rise_time_s)?,
        };
        if self.pending_len == LOAD_SCHEDULE_CAPACITY {
            return Err(LoadError::ScheduleFull);
        }
        let at = self.pending[..self.pending_len].partition_point(|p| p.at_ps <= pending.at_ps);
        self.pending.copy_within(at..self.pending_len, at + 1);
        self.pending[at] = pending;
        self.pending_len += 1;
        if pending.at_ps <= self.now_ps {
            self.activate_due(self.now_ps);
        }
        Ok(())
    }

    /// Command a new target now (the plant's present time), reached after
    /// `rise_time_s` (0 = a step). Scheduled events stay scheduled.
    pub fn set_target(&mut self, torque_nm: f64, rise_time_s: f64) -> Result<(), LoadError> {
        let torque_nm = check_torque(torque_nm)?;
        let rise_ps = rise_to_ps(rise_time_s)?;
        self.start_segment(self.now_ps, torque_nm, rise_ps);
        Ok(())
    }

    /// Drop every scheduled event; the profile in force continues.
    pub fn clear_schedule(&mut self) {
        self.pending_len = 0;
    }

    /// Events waiting in the schedule.
    pub fn pending_events(&self) -> usize {
        self.pending_len
    }

    /// How the commanded torque reaches the shaft.
    pub fn characteristic(&self) -> LoadCharacteristic {
        self.characteristic
    }

    /// Change how commanded torque reaches the shaft (from the next
    /// integration step on).
    pub fn set_characteristic(&mut self, c: LoadCharacteristic) -> Result<(), LoadError> {
        if let LoadCharacteristic::Brake {
            zero_speed_band_rad_s,
        } = c
        {
            if !(zero_speed_band_rad_s.is_finite() && zero_speed_band_rad_s > 0.0) {
                return Err(LoadError::Band(zero_speed_band_rad_s));
            }
        }
        self.characteristic = c;
        Ok(())
    }

    /// Commanded torque at the plant's present time, N m.
    pub fn commanded_torque_nm(&self) -> f64 {
        self.segment
            .commanded_nm(span_s(self.segment.start_ps, self.now_ps))
    }

    /// The torque the profile in force is heading for, N m.
    pub fn target_torque_nm(&self) -> f64 {
        self.segment.to_nm
    }

    /// True load torque on the shaft at the present time, N m (positive
    /// opposes positive rotation).
    pub fn shaft_torque_nm(&self) -> f64 {
        self.shaft_torque_nm
    }

    /// What the stand's torque sensor reports: the shaft torque on the
    /// 1 mN m grid of the load-stand frames (`scaling::torque_to_raw`).
    pub fn measured_torque_nm(&self) -> f64 {
        scaling::torque_from_raw(scaling::torque_to_raw(self.shaft_torque_nm))
    }

    // ---- used by the plant's integrator ----

    /// Make every command due at or before `t_ps` the one in force, starting
    /// at `t_ps` (the integrator splits at each command's instant, so only a
    /// command scheduled in the past starts later than asked: now).
    pub(crate) fn activate_due(&mut self, t_ps: u64) {
        while self.pending_len > 0 && self.pending[0].at_ps <= t_ps {
            let p = self.pending[0];
            self.pending.copy_within(1..self.pending_len, 0);
            self.pending_len -= 1;
            self.start_segment(t_ps, p.torque_nm, p.rise_ps);
        }
    }

    /// The first instant after `t_ps` where the profile has a kink or a jump
    /// (a scheduled command or the end of a ramp).
    pub(crate) fn next_breakpoint_after(&self, t_ps: u64) -> Option<u64> {
        let ramp_end = self.segment.start_ps.saturating_add(self.segment.rise_ps);
        let ramp_end = (ramp_end > t_ps).then_some(ramp_end);
        let next_cmd = (self.pending_len > 0).then(|| self.pending[0].at_ps);
        match (ramp_end, next_cmd) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Shaft torque `offset_s` after `t_ps` at speed `omega_m_rad_s`; valid
    /// while no breakpoint lies in between.
    pub(crate) fn torque_at(&self, t_ps: u64, offset_s: f64, omega_m_rad_s: f64) -> f64 {
        let since = span_s(self.segment.start_ps, t_ps) + offset_s;
        self.characteristic
            .shaft_torque_nm(self.segment.commanded_nm(since), omega_m_rad_s)
    }

    /// Largest `|d TL / d omega|` the stand can present at any speed within
    /// `omega_margin_rad_s` of `omega_m_rad_s` under the profile in force
    /// and every scheduled command, N m s/rad: the brake's slope inside its
    /// zero-speed band, zero outside it and for a constant load. The
    /// integrator sizes its sub-steps by it (a stiff band needs short ones).
    pub(crate) fn max_slope_nm_s_rad(&self, omega_m_rad_s: f64, omega_margin_rad_s: f64) -> f64 {
        let LoadCharacteristic::Brake {
            zero_speed_band_rad_s,
        } = self.characteristic
        else {
            return 0.0;
        };
        if omega_m_rad_s.abs() - omega_margin_rad_s >= zero_speed_band_rad_s {
            return 0.0;
        }
        let torque_nm = self.pending[..self.pending_len]
            .iter()
            .map(|p| p.torque_nm.abs())
            .fold(
                self.segment.from_nm.abs().max(self.segment.to_nm.abs()),
                f64::max,
            );
        torque_nm / zero_speed_band_rad_s
    }

    /// Move the stand's clock to the plant's time and refresh the sensor.
    pub(crate) fn set_now(&mut self, t_ps: u64, omega_m_rad_s: f64) {
        self.now_ps = t_ps;
        self.shaft_torque_nm = self.torque_at(t_ps, 0.0, omega_m_rad_s);
    }

    fn start_segment(&mut self, start_ps: u64, to_nm: f64, rise_ps: u64) {
        let from_nm = self
            .segment
            .commanded_nm(span_s(self.segment.start_ps, start_ps));
        self.segment = Segment {
            from_nm,
            to_nm,
            start_ps,
            rise_ps,
        };
    }
}

fn check_torque(torque_nm: f64) -> Result<f64, LoadError> {
    if torque_nm.is_finite() && torque_nm.abs() <= MAX_LOAD_TORQUE_NM {
        Ok(torque_nm)
    } else {
        Err(LoadError::Torque(torque_nm))
    }
}

fn rise_to_ps(rise_time_s: f64) -> Result<u64, LoadError> {
    if rise_time_s.is_finite() && (0.0..=MAX_RISE_TIME_S.min(MAX_TIME_S)).contains(&rise_time_s) {
        s_to_ps(rise_time_s).ok_or(LoadError::RiseTime(rise_time_s))
    } else {
        Err(LoadError::RiseTime(rise_time_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_commands_change_nothing() {
        let mut s = LoadStand::new();
        assert!(matches!(
            s.schedule(LoadEvent::Step {
                at_s: f64::NAN,
                torque_nm: 1.0
            }),
            Err(LoadError::Time(_))
        ));
        assert!(matches!(
            s.schedule(LoadEvent::Step {
                at_s: -1.0,
                torque_nm: 1.0
            }),
            Err(LoadError::Time(_))
        ));
        assert_eq!(s.pending_events(), 0);
        assert_eq!(s.set_target(100.0, 0.0), Err(LoadError::Torque(100.0)));
        assert_eq!(s.set_target(1.0, -1.0), Err(LoadError::RiseTime(-1.0)));
        assert_eq!(
            s.set_characteristic(LoadCharacteristic::Brake {
                zero_speed_band_rad_s: 0.0
            }),
            Err(LoadError::Band(0.0))
        );
        assert_eq!(s.commanded_torque_nm(), 0.0);
        assert_eq!(s.characteristic(), LoadCharacteristic::default());
    }

    #[test]
    fn schedule_is_ordered_and_bounded() {
        let mut s = LoadStand::new();
        for k in (0..LOAD_SCHEDULE_CAPACITY).rev() {
            s.schedule(LoadEvent::Step {
                at_s: 1.0 + k as f64,
                torque_nm: k as f64,
            })
            .unwrap();
        }
        assert_eq!(
            s.schedule(LoadEvent::Step {
                at_s: 0.5,
                torque_nm: 1.0
            }),
            Err(LoadError::ScheduleFull)
        );
        assert_eq!(s.next_breakpoint_after(0), Some(1_000_000_000_000));
        s.activate_due(2_500_000_000_000);
        assert_eq!(s.pending_events(), LOAD_SCHEDULE_CAPACITY - 2);
        assert_eq!(s.target_torque_nm(), 1.0);
    }

    #[test]
    fn ramp_starts_from_value_in_force() {
        let mut s = LoadStand::new();
        s.set_characteristic(LoadCharacteristic::Constant).unwrap();
        s.set_target(1.0, 0.0).unwrap();
        s.schedule(LoadEvent::Ramp {
            at_s: 1.0,
            torque_nm: 3.0,
            rise_time_s: 2.0,
        })
        .unwrap();
        s.activate_due(1_000_000_000_000);
        assert_eq!(
            s.next_breakpoint_after(1_000_000_000_000),
            Some(3_000_000_000_000)
        );
        assert!((s.torque_at(1_000_000_000_000, 1.0, 0.0) - 2.0).abs() < 1e-15);
        assert_eq!(s.torque_at(1_000_000_000_000, 5.0, 0.0), 3.0);
    }

    #[test]
    fn scheduling_in_picoseconds_is_scheduling_at_that_instant() {
        let at_s = 0.3 + 0.37 * pmsm_core::SAMPLE_PERIOD_S;
        let mut by_s = LoadStand::new();
        by_s.schedule(LoadEvent::Step {
            at_s,
            torque_nm: 2.0,
        })
        .unwrap();
        let mut by_ps = LoadStand::new();
        let at_ps = crate::time_s_to_ps(at_s).unwrap();
        assert_eq!(at_ps, 300_018_500_000);
        by_ps.schedule_at_ps(at_ps, 2.0, 0.0).unwrap();
        assert_eq!(by_s.pending, by_ps.pending);
        assert_eq!(by_s.next_breakpoint_after(0), Some(at_ps));
        assert!(matches!(
            by_ps.schedule_at_ps(u64::MAX, 2.0, 0.0),
            Err(LoadError::Time(_))
        ));
        assert_eq!(by_ps.pending_events(), 1);
    }

    #[test]
    fn brake_opposes_rotation_and_vanishes_at_standstill() {
        let b = LoadCharacteristic::default();
        assert_eq!(b.shaft_torque_nm(2.0, 100.0), 2.0);
        assert_eq!(b.shaft_torque_nm(2.0, -100.0), -2.0);
        assert_eq!(b.shaft_torque_nm(-2.0, 100.0), 2.0);
        assert_eq!(b.shaft_torque_nm(2.0, 0.0), 0.0);
        assert_eq!(b.shaft_torque_nm(2.0, 0.5), 1.0);
        assert_eq!(LoadCharacteristic::Constant.shaft_torque_nm(2.0, 0.0), 2.0);
    }
}
