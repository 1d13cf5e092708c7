//! Acceptance filters: plain `(id, mask)` pairs, as a CAN controller (and
//! the SocketCAN `can_filter`) has them.

use crate::raw::{RawFrame, MAX_STANDARD_ID};

/// Accepts a frame when `frame.id & mask == id & mask`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct IdFilter {
    /// The identifier bits to compare with.
    pub id: u16,
    /// Which bits of the identifier are compared (1 = must match).
    pub mask: u16,
}

impl IdFilter {
    /// Matches every frame.
    pub const ACCEPT_ALL: IdFilter = IdFilter { id: 0, mask: 0 };
    /// Matches no frame (ids are 11-bit, so bit 15 never matches): for a
    /// transmit-only endpoint, whose queue would otherwise fill up.
    pub const ACCEPT_NONE: IdFilter = IdFilter {
        id: 0x8000,
        mask: 0x8000,
    };

    /// A filter for exactly one identifier.
    pub const fn exact(id: u16) -> IdFilter {
        IdFilter {
            id,
            mask: MAX_STANDARD_ID,
        }
    }

    /// Whether this filter accepts an identifier.
    #[inline]
    pub const fn accepts_id(&self, id: u16) -> bool {
        id & self.mask == self.id & self.mask
    }

    /// Whether this filter accepts a frame.
    #[inline]
    pub const fn accepts(&self, frame: &RawFrame) -> bool {
        self.accepts_id(frame.id)
    }
}

/// Whether any filter of a set accepts an identifier; an empty set accepts
/// everything (as an unfiltered socket does).
#[inline]
pub fn any_accepts(filters: &[IdFilter], id: u16) -> bool {
    filters.is_empty() || filters.iter().any(|f| f.accepts_id(id))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_and_masked() {
        let f = IdFilter::exact(0x123);
        assert!(f.accepts_id(0x123));
        assert!(!f.accepts_id(0x124));
        let group = IdFilter {
            id: 0x100,
            mask: 0x7F0,
        };
        assert!(group.accepts_id(0x10F));
        assert!(!group.accepts_id(0x110));
        assert!(IdFilter::ACCEPT_ALL.accepts_id(0x7FF));
        assert!((0..=0x7FF).all(|id| !IdFilter::ACCEPT_NONE.accepts_id(id)));
        assert!(any_accepts(&[], 0x55));
        assert!(!any_accepts(&[f, group], 0x200));
        assert!(any_accepts(&[f, group], 0x105));
    }
}
