//! Rolling u8 sequence counters: every Command carries one, every Feedback
//! echoes it, LoadCommand/LoadFeedback do the same.

use core::fmt;

/// A frame arrived with another sequence number than the one expected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SequenceError {
    /// The sequence number expected.
    pub expected: u8,
    /// The sequence number received.
    pub got: u8,
}

impl SequenceError {
    /// Frames missing between `expected` and `got`, counted forward modulo 256.
    /// A stale or repeated frame shows up as a large count (255 for a repeat
    /// of the previous one): a u8 counter cannot tell the two apart.
    pub const fn lost(&self) -> u8 {
        self.got.wrapping_sub(self.expected)
    }
}

impl fmt::Display for SequenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "sequence {} where {} was expected ({} lost modulo 256)",
            self.got,
            self.expected,
            self.lost()
        )
    }
}

impl core::error::Error for SequenceError {}

/// `Ok` when `got == expected`.
pub const fn check_sequence(expected: u8, got: u8) -> Result<(), SequenceError> {
    if expected == got {
        Ok(())
    } else {
        Err(SequenceError { expected, got })
    }
}

/// Follows one stream of sequence numbers: the first frame sets the phase,
/// every later one must be the previous plus one (mod 256). After a gap it
/// resynchronises on what arrived, so one lost frame is one error, not many.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SequenceTracker {
    expected: Option<u8>,
    gaps: u64,
    lost: u64,
}

impl SequenceTracker {
    /// A tracker that has seen no frame.
    pub const fn new() -> SequenceTracker {
        SequenceTracker {
            expected: None,
            gaps: 0,
            lost: 0,
        }
    }

    /// Check the next sequence number of the stream.
    pub fn observe(&mut self, got: u8) -> Result<(), SequenceError> {
        let result = match self.expected {
            None => Ok(()),
            Some(expected) => check_sequence(expected, got),
        };
        if let Err(e) = result {
            self.gaps += 1;
            self.lost += u64::from(e.lost());
        }
        self.expected = Some(got.wrapping_add(1));
        result
    }

    /// The number the next frame should carry, once the stream has started.
    pub const fn expected(&self) -> Option<u8> {
        self.expected
    }

    /// How many times the stream jumped.
    pub const fn gaps(&self) -> u64 {
        self.gaps
    }

    /// Frames missing in all, by the forward-modulo-256 count of each gap.
    pub const fn lost(&self) -> u64 {
        self.lost
    }

    /// Forget the expected next sequence number (e.g. after the peer
    /// restarted): the next frame is accepted as it comes; counts are kept.
    pub fn forget_phase(&mut self) {
        self.expected = None;
    }
}

/// How a sequence number stands to the last one accepted, on a stream
/// that only moves forward (Commands, DriveStatus): half the u8 circle
/// ahead is new, the rest is old.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Freshness {
    /// The first of the stream (no phase yet): accepted, sets the phase.
    First,
    /// The next one (+1).
    Next,
    /// Ahead by more than one: `lost` frames missing in between; accepted.
    Gap {
        /// Frames missing (1..=126).
        lost: u8,
    },
    /// The same number again: a repeat (or a replay); rejected.
    Repeated,
    /// Behind (up to 128 back): a stale or replayed frame; rejected.
    Stale,
}

impl Freshness {
    /// Accepted (first, next or after a gap).
    pub const fn is_fresh(self) -> bool {
        matches!(
            self,
            Freshness::First | Freshness::Next | Freshness::Gap { .. }
        )
    }
}

/// Where `got` stands to `last` (the last number accepted, `None` before
/// the first): ahead by 1..=127 is fresh, 0 repeated, 128..=255 stale.
pub const fn freshness(last: Option<u8>, got: u8) -> Freshness {
    let Some(last) = last else {
        return Freshness::First;
    };
    match got.wrapping_sub(last) {
        0 => Freshness::Repeated,
        1 => Freshness::Next,
        d if d < 128 => Freshness::Gap { lost: d - 1 },
        _ => Freshness::Stale,
    }
}

/// Accepts a forward-only stream: fresh numbers move the phase on,
/// repeated and stale ones are rejected and counted and move nothing. A
/// receiver that lost more than 127 frames in a row sees the live stream
/// as stale until it [`forget_phase`](Self::forget_phase)s (the drive does
/// so when its watchdog trips, the controller on a new run).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FreshnessFilter {
    last: Option<u8>,
    gaps: u64,
    lost: u64,
    repeated: u64,
    stale: u64,
}

impl FreshnessFilter {
    /// A filter that has accepted nothing.
    pub const fn new() -> FreshnessFilter {
        FreshnessFilter {
            last: None,
            gaps: 0,
            lost: 0,
            repeated: 0,
            stale: 0,
        }
    }

    /// Judges `got`; a fresh one becomes the last accepted.
    pub fn check(&mut self, got: u8) -> Freshness {
        let verdict = freshness(self.last, got);
        match verdict {
            Freshness::First | Freshness::Next => self.last = Some(got),
            Freshness::Gap { lost } => {
                self.gaps += 1;
                self.lost += u64::from(lost);
                self.last = Some(got);
            }
            Freshness::Repeated => self.repeated += 1,
            Freshness::Stale => self.stale += 1,
        }
        verdict
    }

    /// The last number accepted.
    pub const fn last(&self) -> Option<u8> {
        self.last
    }

    /// Forward jumps accepted.
    pub const fn gaps(&self) -> u64 {
        self.gaps
    }

    /// Frames missing over those jumps.
    pub const fn lost(&self) -> u64 {
        self.lost
    }

    /// Repeats rejected.
    pub const fn repeated(&self) -> u64 {
        self.repeated
    }

    /// Stale frames rejected.
    pub const fn stale(&self) -> u64 {
        self.stale
    }

    /// Forget the phase: the next number is accepted as it comes.
    pub fn forget_phase(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn freshness_takes_half_the_circle_ahead() {
        assert_eq!(freshness(None, 9), Freshness::First);
        assert_eq!(freshness(Some(255), 0), Freshness::Next);
        assert_eq!(freshness(Some(10), 13), Freshness::Gap { lost: 2 });
        assert_eq!(freshness(Some(10), 137), Freshness::Gap { lost: 126 });
        assert_eq!(freshness(Some(10), 138), Freshness::Stale);
        assert_eq!(freshness(Some(10), 10), Freshness::Repeated);
        assert_eq!(freshness(Some(10), 9), Freshness::Stale);
        let mut f = FreshnessFilter::new();
        for s in [5u8, 6, 6, 4, 9, 7, 10] {
            f.check(s);
        }
        assert_eq!(f.last(), Some(10));
        assert_eq!((f.repeated(), f.stale(), f.gaps(), f.lost()), (1, 2, 1, 2));
        f.forget_phase();
        assert_eq!(f.check(3), Freshness::First);
    }

    #[test]
    fn lost_count_wraps() {
        assert_eq!(check_sequence(7, 7), Ok(()));
        let e = check_sequence(254, 2).unwrap_err();
        assert_eq!((e.expected, e.got, e.lost()), (254, 2, 4));
        assert_eq!(check_sequence(10, 9).unwrap_err().lost(), 255);
    }

    #[test]
    fn tracker_counts_one_gap_per_jump() {
        let mut t = SequenceTracker::new();
        for s in [250u8, 251, 252, 253, 254, 255, 0, 1] {
            t.observe(s).unwrap();
        }
        assert_eq!(t.expected(), Some(2));
        assert_eq!(
            t.observe(5),
            Err(SequenceError {
                expected: 2,
                got: 5
            })
        );
        t.observe(6).unwrap();
        assert_eq!((t.gaps(), t.lost()), (1, 3));
        t.forget_phase();
        t.observe(100).unwrap();
        assert_eq!(t.gaps(), 1);
    }
}
