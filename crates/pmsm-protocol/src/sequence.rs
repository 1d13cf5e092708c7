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

#[cfg(test)]
mod tests {
    use super::*;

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
