//! Timestamps and the fixed channel order: the two facts every recording, dataset and model
//! agrees on (DESIGN section 3).

use std::fmt;

/// Nanoseconds since the Unix epoch (MCAP's `log_time`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(pub u64);

impl Timestamp {
    /// One second in nanoseconds.
    pub const SECOND_NS: u64 = 1_000_000_000;

    /// From nanoseconds since the epoch.
    pub const fn from_ns(ns: u64) -> Self {
        Timestamp(ns)
    }

    /// Nanoseconds since the epoch.
    pub const fn as_ns(self) -> u64 {
        self.0
    }

    /// This time plus `ns` nanoseconds (saturating).
    pub const fn plus_ns(self, ns: u64) -> Self {
        Timestamp(self.0.saturating_add(ns))
    }

    /// This time plus `s` seconds, rounded to the nearest nanosecond (negative or non-finite
    /// `s` adds nothing).
    pub fn plus_s(self, s: f64) -> Self {
        if s.is_finite() && s > 0.0 {
            self.plus_ns((s * 1e9).round() as u64)
        } else {
            self
        }
    }

    /// Seconds from `earlier` to this time (negative if `earlier` is later).
    pub fn seconds_since(self, earlier: Timestamp) -> f64 {
        if self.0 >= earlier.0 {
            (self.0 - earlier.0) as f64 / 1e9
        } else {
            -((earlier.0 - self.0) as f64 / 1e9)
        }
    }
}

impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.{:09}",
            self.0 / Self::SECOND_NS,
            self.0 % Self::SECOND_NS
        )
    }
}

/// The nine channels of an array sample, in the fixed order of DESIGN section 3. Gas channels
/// are in sensor units (MOx: the divider reading; HCHO: ppb), then %RH, then degC.
pub const CHANNELS: [&str; 9] = [
    "mq3",
    "mq7",
    "mq135",
    "mq136",
    "mq138",
    "tgs2602",
    "hcho",
    "humidity",
    "temperature",
];

/// Number of gas channels (the first seven of [`CHANNELS`]).
pub const GAS_CHANNELS: usize = 7;

/// Number of MOx channels (the first six of [`CHANNELS`]; the seventh gas channel is HCHO).
pub const MOX_CHANNELS: usize = 6;

/// Index of the electrochemical HCHO channel in [`CHANNELS`].
pub const HCHO: usize = 6;

/// Index of humidity in [`CHANNELS`].
pub const HUMIDITY: usize = 7;

/// Index of temperature in [`CHANNELS`].
pub const TEMPERATURE: usize = 8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_and_display() {
        let t = Timestamp::from_ns(1_700_000_000_123_456_789);
        assert_eq!(t.plus_s(0.5).as_ns(), 1_700_000_000_623_456_789);
        assert_eq!(t.plus_s(-1.0), t);
        assert_eq!(t.plus_s(f64::NAN), t);
        assert!((t.plus_ns(250_000_000).seconds_since(t) - 0.25).abs() < 1e-12);
        assert!((t.seconds_since(t.plus_ns(1_000_000_000)) + 1.0).abs() < 1e-12);
        assert_eq!(t.to_string(), "1700000000.123456789");
    }

    #[test]
    fn channel_order_is_the_papers() {
        assert_eq!(CHANNELS[GAS_CHANNELS - 1], "hcho");
        assert_eq!(CHANNELS[HCHO], "hcho");
        assert_eq!(CHANNELS[MOX_CHANNELS - 1], "tgs2602");
        assert_eq!(CHANNELS[HUMIDITY], "humidity");
        assert_eq!(CHANNELS[TEMPERATURE], "temperature");
    }
}
