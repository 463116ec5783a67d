//! How far a frame has got, for a progress bar: the long passes (the cloud rows of a full
//! march, the path tracer's rows per sample) add their work when they start and count it off
//! row by row. Read from any thread while the frame renders.

use std::sync::atomic::{AtomicU64, Ordering};

/// Work done and work announced so far in the frame being rendered (rows of pixels).
#[derive(Debug, Default)]
pub struct FrameProgress {
    done: AtomicU64,
    total: AtomicU64,
}

impl FrameProgress {
    /// No work announced yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Done and total work units so far; the total grows as passes start.
    pub fn counts(&self) -> (u64, u64) {
        (
            self.done.load(Ordering::Relaxed),
            self.total.load(Ordering::Relaxed),
        )
    }

    /// The fraction done, in [0, 1]; `None` before any pass announced its work.
    pub fn fraction(&self) -> Option<f64> {
        let (done, total) = self.counts();
        (total > 0).then(|| (done as f64 / total as f64).min(1.0))
    }

    /// Forgets everything: the next frame starts from nothing.
    pub fn reset(&self) {
        self.done.store(0, Ordering::Relaxed);
        self.total.store(0, Ordering::Relaxed);
    }

    /// A pass is about to do `units` of work.
    pub fn announce(&self, units: u64) {
        self.total.fetch_add(units, Ordering::Relaxed);
    }

    /// `units` of the announced work are done.
    pub fn advance(&self, units: u64) {
        self.done.fetch_add(units, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fraction_counts_announced_work() {
        let p = FrameProgress::new();
        assert_eq!(p.fraction(), None);
        p.announce(10);
        p.advance(4);
        assert_eq!(p.fraction(), Some(0.4));
        p.announce(10);
        assert_eq!(p.fraction(), Some(0.2));
        p.advance(30);
        assert_eq!(p.fraction(), Some(1.0));
        p.reset();
        assert_eq!(p.counts(), (0, 0));
    }
}
