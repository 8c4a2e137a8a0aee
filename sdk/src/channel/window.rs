//! Sequence-number bookkeeping shared by everything that must see a numbered item at most once:
//! replay protection of UDP frames, and energy packets of the passivity layer (a duplicated packet
//! must never create energy).

/// Which sequence numbers (from 1) have been seen, over a window of the newest 64: tells new from
/// late from repeated, and counts gaps.
#[derive(Debug, Default, Clone, Copy)]
pub struct SeqWindow {
    highest: u64,
    bits: u64,
}

/// What a sequence number is to a [`SeqWindow`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    /// Newer than any seen; `gap` numbers were skipped.
    New {
        /// How many numbers were skipped.
        gap: u64,
    },
    /// Older than the newest, inside the window, not seen before.
    Late,
    /// Seen before, zero, or older than the window.
    Replay,
}

impl SeqWindow {
    /// Classifies `seq` without recording it.
    pub fn check(&self, seq: u64) -> Seen {
        if seq == 0 {
            return Seen::Replay;
        }
        if seq > self.highest {
            return Seen::New {
                gap: seq - self.highest - 1,
            };
        }
        let back = self.highest - seq;
        if back >= 64 || self.bits & (1 << back) != 0 {
            Seen::Replay
        } else {
            Seen::Late
        }
    }

    /// Records `seq` as seen (call after [`SeqWindow::check`] said it is not a replay).
    pub fn accept(&mut self, seq: u64) {
        if seq > self.highest {
            let shift = seq - self.highest;
            self.bits = if shift >= 64 { 0 } else { self.bits << shift };
            self.bits |= 1;
            self.highest = seq;
        } else {
            self.bits |= 1 << (self.highest - seq);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_rejects_replays_and_counts_gaps() {
        let mut w = SeqWindow::default();
        assert!(matches!(w.check(0), Seen::Replay));
        for s in [1, 2, 3] {
            assert!(matches!(w.check(s), Seen::New { gap: 0 }));
            w.accept(s);
        }
        assert!(matches!(w.check(2), Seen::Replay));
        assert!(matches!(w.check(6), Seen::New { gap: 2 }));
        w.accept(6);
        assert!(matches!(w.check(4), Seen::Late));
        w.accept(4);
        assert!(matches!(w.check(4), Seen::Replay));
        w.accept(100);
        assert!(matches!(w.check(36), Seen::Replay), "older than the window");
        assert!(matches!(w.check(37), Seen::Late));
    }
}
