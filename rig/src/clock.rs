//! Time, injected: logic reads the time and waits only through a [`Clock`], so the same run
//! engine runs against the wall clock on the real rig and against a [`SimClock`] in simulation,
//! where waiting costs nothing.

use scensory_labeling::Timestamp;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A source of time that can also wait.
pub trait Clock: Send + Sync {
    /// The current time.
    fn now(&self) -> Timestamp;

    /// Returns once the time is at least `t` (at once if it already is).
    fn sleep_until(&self, t: Timestamp);
}

/// The host's wall clock (the real rig).
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now(&self) -> Timestamp {
        let ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        Timestamp::from_ns(ns)
    }

    fn sleep_until(&self, t: Timestamp) {
        let now = self.now();
        if t > now {
            std::thread::sleep(std::time::Duration::from_nanos(t.as_ns() - now.as_ns()));
        }
    }
}

/// Simulated time: it moves only when someone waits on it (or calls [`SimClock::advance_to`]).
/// Clones share one time, so every simulated backend and the run engine see the same instant.
#[derive(Debug, Clone)]
pub struct SimClock {
    now_ns: Arc<AtomicU64>,
}

impl SimClock {
    /// A clock that starts at `start`.
    pub fn new(start: Timestamp) -> Self {
        Self {
            now_ns: Arc::new(AtomicU64::new(start.as_ns())),
        }
    }

    /// Moves the time forward to `t`; never backwards.
    pub fn advance_to(&self, t: Timestamp) {
        self.now_ns.fetch_max(t.as_ns(), Ordering::SeqCst);
    }

    /// Moves the time forward by `s` seconds.
    pub fn advance_s(&self, s: f64) {
        self.advance_to(self.now().plus_s(s));
    }
}

impl Clock for SimClock {
    fn now(&self) -> Timestamp {
        Timestamp::from_ns(self.now_ns.load(Ordering::SeqCst))
    }

    fn sleep_until(&self, t: Timestamp) {
        self.advance_to(t);
    }
}

/// Simulated time paced against the wall: `speed` simulated seconds pass per wall second, so a
/// person can watch a simulated run live (and a test can interrupt one mid-trial). Waiting sleeps
/// on the wall clock, then moves the simulated time. A jump made directly on the simulated clock
/// (to the next day's start) is not slept through: pacing restarts from there.
#[derive(Debug)]
pub struct PacedClock {
    sim: SimClock,
    speed: f64,
    /// Simulated and wall time pacing counts from.
    anchor: std::sync::Mutex<(Timestamp, std::time::Instant)>,
}

impl PacedClock {
    /// Paces `sim` at `speed` (> 0) from now.
    pub fn new(sim: SimClock, speed: f64) -> Self {
        let anchor = std::sync::Mutex::new((sim.now(), std::time::Instant::now()));
        Self { sim, speed, anchor }
    }
}

impl Clock for PacedClock {
    fn now(&self) -> Timestamp {
        self.sim.now()
    }

    fn sleep_until(&self, t: Timestamp) {
        let now = self.sim.now();
        let Ok(mut anchor) = self.anchor.lock() else {
            self.sim.advance_to(t);
            return;
        };
        let wall = std::time::Instant::now();
        let paced_now = anchor.1
            + std::time::Duration::from_secs_f64(
                (now.seconds_since(anchor.0) / self.speed).max(0.0),
            );
        if paced_now > wall + std::time::Duration::from_secs(1) {
            // The simulated clock jumped ahead of the pace: pace from here.
            *anchor = (now, wall);
        }
        let due = t.seconds_since(anchor.0) / self.speed;
        if due.is_finite() && due > 0.0 {
            let due = anchor.1 + std::time::Duration::from_secs_f64(due);
            if due > wall {
                std::thread::sleep(due - wall);
            }
        }
        self.sim.advance_to(t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_is_shared_and_monotonic() {
        let a = SimClock::new(Timestamp::from_ns(1_000));
        let b = a.clone();
        a.sleep_until(Timestamp::from_ns(5_000));
        assert_eq!(b.now().as_ns(), 5_000);
        b.sleep_until(Timestamp::from_ns(2_000));
        assert_eq!(
            a.now().as_ns(),
            5_000,
            "waiting for the past does not rewind"
        );
        a.advance_s(0.5);
        assert_eq!(b.now().as_ns(), 500_005_000);
    }

    #[test]
    fn system_clock_reads_the_epoch() {
        // After 2020-01-01: the clock is real, not zero.
        assert!(SystemClock.now().as_ns() > 1_577_836_800 * Timestamp::SECOND_NS);
    }
}
