//! Capped exponential backoff for reconnecting to an unreachable coordinator.

use std::time::Duration;

/// Delays that double from `initial` up to `cap`.
#[derive(Clone, Debug)]
pub struct Backoff {
    initial: Duration,
    cap: Duration,
    next: Duration,
}

impl Backoff {
    /// Starts at `initial`, never exceeding `cap`.
    pub fn new(initial: Duration, cap: Duration) -> Backoff {
        Backoff {
            initial,
            cap,
            next: initial,
        }
    }

    /// The delay to wait now; the following one doubles.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.cap);
        d
    }

    /// The delay to wait now, but no longer than `left` (the time to a deadline); the following one doubles.
    pub fn next_delay_within(&mut self, left: Duration) -> Duration {
        self.next_delay().min(left)
    }

    /// Back to the initial delay (after a success).
    pub fn reset(&mut self) {
        self.next = self.initial;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubles_up_to_the_cap_and_resets() {
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_millis(350));
        let got: Vec<u128> = (0..4).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(got, vec![100, 200, 350, 350]);
        b.reset();
        assert_eq!(b.next_delay(), Duration::from_millis(100));
    }

    #[test]
    fn a_delay_never_passes_the_deadline() {
        // `--reconnect-timeout 4`: after waits of 0.1 + 0.2 + 0.4 + 0.8 + 1.6 s, 0.9 s are left, not 3.2.
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_secs(5));
        let timeout = Duration::from_secs(4);
        let mut waited = Duration::ZERO;
        let mut delays = Vec::new();
        while waited < timeout {
            let d = b.next_delay_within(timeout - waited);
            delays.push(d.as_millis());
            waited += d;
        }
        assert_eq!(delays, vec![100, 200, 400, 800, 1600, 900]);
        assert_eq!(waited, timeout);
        // The cap does not change the doubling behind it.
        assert_eq!(b.next_delay(), Duration::from_millis(5000));
    }
}
