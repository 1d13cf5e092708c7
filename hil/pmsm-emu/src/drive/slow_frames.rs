//! The slow-frame schedule: DriveStatus, LoadFeedback and Heartbeat at
//! their intervals, at most one per period besides the Feedback.
//!
//! When several are due the others wait for the next periods (status
//! first, then load, then heartbeat), so that no period carries a burst (on
//! a real bus, and in the drive's own time budget: under emulation one send
//! costs several microseconds of the 50). Each interval restarts from the
//! period its frame went out, so colliding intervals drift apart and stay
//! apart.

/// A frame the drive sends at its own slow rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SlowFrame {
    /// DriveStatus.
    Status,
    /// LoadFeedback.
    LoadFeedback,
    /// The drive's Heartbeat.
    Heartbeat,
}

/// When each slow frame is due next, in periods (ticks) of the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct SlowFrameSchedule {
    status_every: u64,
    load_feedback_every: u64,
    heartbeat_every: u64,
    next_status: u64,
    next_load_feedback: u64,
    next_heartbeat: u64,
    /// The period that carried the last slow frame.
    last_tick: Option<u64>,
}

impl SlowFrameSchedule {
    /// All three due at tick 0, then every so many periods.
    pub(crate) fn new(status_every: u32, load_feedback_every: u32, heartbeat_every: u32) -> Self {
        SlowFrameSchedule {
            status_every: u64::from(status_every),
            load_feedback_every: u64::from(load_feedback_every),
            heartbeat_every: u64::from(heartbeat_every),
            next_status: 0,
            next_load_feedback: 0,
            next_heartbeat: 0,
            last_tick: None,
        }
    }

    /// A new run: all due again from tick 0.
    pub(crate) fn restart(&mut self) {
        self.next_status = 0;
        self.next_load_feedback = 0;
        self.next_heartbeat = 0;
        self.last_tick = None;
    }

    /// The frame to send in period `tick`, if one is due and none went out
    /// in this period yet; it counts as sent.
    pub(crate) fn due(&mut self, tick: u64) -> Option<SlowFrame> {
        if self.last_tick == Some(tick) {
            return None;
        }
        let frame = if tick >= self.next_status {
            self.next_status = tick + self.status_every;
            SlowFrame::Status
        } else if tick >= self.next_load_feedback {
            self.next_load_feedback = tick + self.load_feedback_every;
            SlowFrame::LoadFeedback
        } else if tick >= self.next_heartbeat {
            self.next_heartbeat = tick + self.heartbeat_every;
            SlowFrame::Heartbeat
        } else {
            return None;
        };
        self.last_tick = Some(tick);
        Some(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_frame_per_period_and_colliding_intervals_drift_apart() {
        let mut s = SlowFrameSchedule::new(4, 2, 8);
        let sent: Vec<_> = (0..10).map(|t| s.due(t)).collect();
        use SlowFrame::*;
        assert_eq!(
            sent,
            [
                Some(Status),
                Some(LoadFeedback),
                Some(Heartbeat),
                Some(LoadFeedback),
                Some(Status),
                Some(LoadFeedback),
                None,
                Some(LoadFeedback),
                Some(Status),
                Some(LoadFeedback),
            ]
        );
        // Asked twice in one period: the second time nothing.
        let mut s = SlowFrameSchedule::new(1, 1, 1);
        assert_eq!(s.due(0), Some(Status));
        assert_eq!(s.due(0), None);
        s.restart();
        assert_eq!(s.due(0), Some(Status));
        assert_eq!(s.due(1), Some(Status));
    }
}
