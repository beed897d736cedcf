//! Civil dates and times of day for campaign schedules (proleptic Gregorian), with the day-count
//! arithmetic written out (Howard Hinnant's `days_from_civil` / `civil_from_days`), and the
//! campaign's time zone ([`Zone`], an IANA zone from `jiff`'s bundled database), which turns a
//! day's date and start time into an instant and an instant back into the lab's date: a campaign
//! day is a date on the lab's wall calendar, and its trials start at the lab's time of day.

use scensory_labeling::Timestamp;
use serde::{Serialize, Serializer};
use std::fmt;

/// A calendar date (UTC), shown and written as `YYYY-MM-DD`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Date {
    year: i32,
    month: u8,
    day: u8,
}

/// Earliest year a campaign date may have: a [`Timestamp`] cannot hold an earlier midnight.
const MIN_YEAR: i32 = 1970;
/// Latest year a campaign date may have (four digits in `YYYY-MM-DD`).
const MAX_YEAR: i32 = 9999;

fn is_leap(year: i32) -> bool {
    (year % 4 == 0 && year % 100 != 0) || year % 400 == 0
}

fn days_in_month(year: i32, month: u8) -> u8 {
    match month {
        1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
        4 | 6 | 9 | 11 => 30,
        2 if is_leap(year) => 29,
        2 => 28,
        _ => 0,
    }
}

impl Date {
    /// The date `year-month-day`, if it exists and its year is in 1970..=9999.
    pub fn new(year: i32, month: u8, day: u8) -> Option<Date> {
        let valid = (MIN_YEAR..=MAX_YEAR).contains(&year)
            && (1..=12).contains(&month)
            && day >= 1
            && day <= days_in_month(year, month);
        valid.then_some(Date { year, month, day })
    }

    /// Parses `YYYY-MM-DD` (exactly that form: four, two and two digits).
    pub fn parse(text: &str) -> Option<Date> {
        let b = text.as_bytes();
        let digits = |r: std::ops::Range<usize>| {
            b.get(r.clone())
                .filter(|s| s.iter().all(u8::is_ascii_digit))
                .and_then(|_| text.get(r))
                .and_then(|s| s.parse::<u32>().ok())
        };
        if b.len() != 10 || b.get(4) != Some(&b'-') || b.get(7) != Some(&b'-') {
            return None;
        }
        let year = i32::try_from(digits(0..4)?).ok()?;
        let month = u8::try_from(digits(5..7)?).ok()?;
        let day = u8::try_from(digits(8..10)?).ok()?;
        Date::new(year, month, day)
    }

    /// The date `days` after 1970-01-01 (Hinnant's `civil_from_days`); `None` outside the years
    /// [`Date::new`] accepts.
    pub fn from_days_since_epoch(days: i64) -> Option<Date> {
        let z = days + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z.rem_euclid(146_097); // [0, 146096]
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365; // [0, 399]
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100); // [0, 365], from March 1
        let mp = (5 * doy + 2) / 153; // [0, 11], March = 0
        let day = doy - (153 * mp + 2) / 5 + 1;
        let month = if mp < 10 { mp + 3 } else { mp - 9 };
        let year = yoe + era * 400 + i64::from(month <= 2);
        Date::new(
            i32::try_from(year).ok()?,
            u8::try_from(month).ok()?,
            u8::try_from(day).ok()?,
        )
    }

    /// Days since 1970-01-01 (Hinnant's `days_from_civil`).
    pub fn days_since_epoch(&self) -> i64 {
        let m = i64::from(self.month);
        // Years start on March 1, so the leap day is the last day of the year.
        let y = i64::from(self.year) - i64::from(m <= 2);
        let era = y.div_euclid(400);
        let yoe = y.rem_euclid(400); // [0, 399]
        let mp = if m > 2 { m - 3 } else { m + 9 }; // March = 0
        let doy = (153 * mp + 2) / 5 + i64::from(self.day) - 1; // [0, 365]
        let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy; // [0, 146096]
        era * 146_097 + doe - 719_468
    }

    /// The date `days` later (earlier if negative); `None` past the years [`Date::new`] accepts.
    pub fn plus_days(&self, days: i64) -> Option<Date> {
        Date::from_days_since_epoch(self.days_since_epoch().checked_add(days)?)
    }

    /// Whole days from `earlier` to this date (negative if `earlier` is later).
    pub fn days_since(&self, earlier: &Date) -> i64 {
        self.days_since_epoch() - earlier.days_since_epoch()
    }

    /// This date's midnight, UTC.
    pub fn midnight(&self) -> Timestamp {
        // Dates start in 1970, so the day count is never negative.
        let days = u64::try_from(self.days_since_epoch()).unwrap_or(0);
        Timestamp::from_ns(days.saturating_mul(86_400 * Timestamp::SECOND_NS))
    }

    /// The year.
    pub fn year(&self) -> i32 {
        self.year
    }

    /// The month, 1..=12.
    pub fn month(&self) -> u8 {
        self.month
    }

    /// The day of the month, 1..=31.
    pub fn day(&self) -> u8 {
        self.day
    }
}

impl fmt::Display for Date {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:04}-{:02}-{:02}", self.year, self.month, self.day)
    }
}

impl Serialize for Date {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// A time of day (UTC), shown and written as `HH:MM`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TimeOfDay {
    minutes: u16,
}

impl TimeOfDay {
    /// `hour:minute`, if it is a time of day (00:00 to 23:59).
    pub fn new(hour: u8, minute: u8) -> Option<TimeOfDay> {
        (hour < 24 && minute < 60).then(|| TimeOfDay {
            minutes: u16::from(hour) * 60 + u16::from(minute),
        })
    }

    /// Parses `HH:MM` (two digits each, 24-hour clock).
    pub fn parse(text: &str) -> Option<TimeOfDay> {
        let (h, m) = text.split_once(':')?;
        let two = |s: &str| {
            (s.len() == 2 && s.bytes().all(|b| b.is_ascii_digit()))
                .then(|| s.parse::<u8>().ok())
                .flatten()
        };
        TimeOfDay::new(two(h)?, two(m)?)
    }

    /// The hour, 0..=23.
    pub fn hour(&self) -> u8 {
        u8::try_from(self.minutes / 60).unwrap_or(0)
    }

    /// The minute, 0..=59.
    pub fn minute(&self) -> u8 {
        u8::try_from(self.minutes % 60).unwrap_or(0)
    }

    /// Seconds since midnight.
    pub fn seconds(&self) -> u64 {
        u64::from(self.minutes) * 60
    }

    /// This time of day on `date`.
    pub fn on(&self, date: &Date) -> Timestamp {
        date.midnight()
            .plus_ns(self.seconds() * Timestamp::SECOND_NS)
    }
}

impl fmt::Display for TimeOfDay {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:02}:{:02}", self.hour(), self.minute())
    }
}

/// A campaign's time zone: an IANA name (`Europe/Berlin`, `UTC`) resolved in the tz database
/// bundled into the binary (never the host's, so a campaign file means the same instants on
/// every machine), daylight saving included.
#[derive(Debug, Clone)]
pub struct Zone {
    name: String,
    tz: jiff::tz::TimeZone,
}

impl PartialEq for Zone {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
    }
}

impl Zone {
    /// The name campaigns without a `time_zone` are in.
    pub const UTC: &str = "UTC";

    /// UTC.
    pub fn utc() -> Zone {
        Zone {
            name: Self::UTC.into(),
            tz: jiff::tz::TimeZone::UTC,
        }
    }

    /// The zone named `name`, if the database has it.
    pub fn parse(name: &str) -> Option<Zone> {
        let tz = jiff::tz::TimeZone::get(name).ok()?;
        Some(Zone {
            name: name.to_string(),
            tz,
        })
    }

    /// Its IANA name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether this is UTC (what older campaign files meant).
    pub fn is_utc(&self) -> bool {
        self.name == Self::UTC
    }

    /// The instant the lab's clocks show `time` on `date`. A time that a daylight-saving jump
    /// skips is read past the jump, one that repeats at its first occurrence (jiff's
    /// "compatible" rule, as RFC 5545 calendars do).
    pub fn instant(&self, date: &Date, time: &TimeOfDay) -> Timestamp {
        let civil = jiff::civil::DateTime::new(
            i16::try_from(date.year).unwrap_or(i16::MAX),
            i8::try_from(date.month).unwrap_or(1),
            i8::try_from(date.day).unwrap_or(1),
            i8::try_from(time.hour()).unwrap_or(0),
            i8::try_from(time.minute()).unwrap_or(0),
            0,
            0,
        );
        civil
            .ok()
            .and_then(|c| self.tz.to_zoned(c).ok())
            .and_then(|z| u64::try_from(z.timestamp().as_nanosecond()).ok())
            .map_or_else(|| time.on(date), Timestamp::from_ns)
    }

    /// The lab's date and time of day at instant `t`.
    pub fn local(&self, t: Timestamp) -> (Date, TimeOfDay) {
        let zoned = jiff::Timestamp::from_nanosecond(i128::from(t.as_ns()))
            .map(|ts| ts.to_zoned(self.tz.clone()));
        let Ok(z) = zoned else {
            return (
                Date {
                    year: MIN_YEAR,
                    month: 1,
                    day: 1,
                },
                TimeOfDay { minutes: 0 },
            );
        };
        let date = Date::new(
            i32::from(z.year()),
            u8::try_from(z.month()).unwrap_or(1),
            u8::try_from(z.day()).unwrap_or(1),
        )
        .unwrap_or(Date {
            year: MIN_YEAR,
            month: 1,
            day: 1,
        });
        let time = TimeOfDay::new(
            u8::try_from(z.hour()).unwrap_or(0),
            u8::try_from(z.minute()).unwrap_or(0),
        )
        .unwrap_or(TimeOfDay { minutes: 0 });
        (date, time)
    }
}

impl fmt::Display for Zone {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(&self.name)
    }
}

impl Serialize for Zone {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.name)
    }
}

impl Serialize for TimeOfDay {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zone(name: &str) -> Zone {
        Zone::parse(name).unwrap_or_else(|| panic!("{name} is a zone"))
    }

    fn hm(h: u8, m: u8) -> TimeOfDay {
        TimeOfDay::new(h, m).unwrap_or_else(|| panic!("{h}:{m}"))
    }

    #[test]
    fn zones_turn_the_labs_wall_clock_into_instants_and_back_by_hand() {
        let berlin = zone("Europe/Berlin");
        // Winter: CET, UTC+1. 2026-12-21 09:00 in Berlin is 08:00 UTC.
        let winter = d("2026-12-21");
        let t = berlin.instant(&winter, &hm(9, 0));
        assert_eq!(t, hm(8, 0).on(&winter));
        assert_eq!(berlin.local(t), (winter, hm(9, 0)));
        // Summer: CEST, UTC+2.
        let summer = d("2026-07-01");
        assert_eq!(berlin.instant(&summer, &hm(9, 0)), hm(7, 0).on(&summer));
        // 2026-03-29 02:30 does not exist in Berlin (02:00 -> 03:00): read past the jump, 03:30
        // CEST = 01:30 UTC.
        let spring = d("2026-03-29");
        assert_eq!(berlin.instant(&spring, &hm(2, 30)), hm(1, 30).on(&spring));
        // Late evening in New York is already tomorrow in UTC, and the lab's date is today.
        let ny = zone("America/New_York");
        let t = ny.instant(&winter, &hm(22, 0));
        assert_eq!(t, hm(3, 0).on(&d("2026-12-22")));
        assert_eq!(ny.local(t).0, winter);
        // UTC is the identity, and what campaigns without a zone are in.
        assert_eq!(
            Zone::utc().instant(&winter, &hm(9, 0)),
            hm(9, 0).on(&winter)
        );
        assert!(Zone::utc().is_utc() && zone("UTC").is_utc());
        assert_eq!(Zone::parse("Mars/Olympus_Mons"), None);
    }

    fn d(text: &str) -> Date {
        let Some(date) = Date::parse(text) else {
            panic!("{text} is a date")
        };
        date
    }

    #[test]
    fn days_since_epoch_by_hand() {
        // `date -u -d 2026-12-14 +%s` / 86400 = 20801: 56 years of 365 days, 14 leap days
        // (1972..=2024), then 347 days into 2026.
        assert_eq!(d("2026-12-14").days_since_epoch(), 20_801);
        assert_eq!(d("1970-01-01").days_since_epoch(), 0);
        assert_eq!(d("2000-03-01").days_since_epoch(), 11_017);
        assert_eq!(d("2024-02-29").days_since_epoch(), 19_782);
        assert_eq!(
            d("2026-12-14").midnight().as_ns(),
            20_801 * 86_400 * 1_000_000_000
        );
    }

    #[test]
    fn leap_years() {
        assert!(Date::parse("2024-02-29").is_some());
        assert!(Date::parse("2000-02-29").is_some());
        assert!(Date::parse("2100-02-29").is_none());
        assert!(Date::parse("2026-02-29").is_none());
        assert_eq!(d("2024-02-28").plus_days(1), Some(d("2024-02-29")));
        assert_eq!(d("2024-02-29").plus_days(1), Some(d("2024-03-01")));
        assert_eq!(d("2100-02-28").plus_days(1), Some(d("2100-03-01")));
        assert_eq!(d("2026-12-31").plus_days(1), Some(d("2027-01-01")));
        assert_eq!(d("2025-03-01").days_since(&d("2024-03-01")), 365);
        assert_eq!(d("2024-03-01").days_since(&d("2023-03-01")), 366);
    }

    #[test]
    fn round_trip_every_day_of_four_centuries() {
        let start = d("1970-01-01").days_since_epoch();
        for n in start..start + 146_097 * 2 {
            let Some(date) = Date::from_days_since_epoch(n) else {
                panic!("day {n} is a date")
            };
            assert_eq!(date.days_since_epoch(), n, "{date}");
            assert_eq!(Date::parse(&date.to_string()), Some(date));
        }
    }

    #[test]
    fn bad_dates_and_times_are_refused() {
        for bad in [
            "2026-13-01",
            "2026-00-10",
            "2026-04-31",
            "26-12-14",
            "2026/12/14",
            "2026-1-14",
            "1969-12-31",
            "+026-12-14",
            "",
        ] {
            assert!(Date::parse(bad).is_none(), "{bad}");
        }
        assert_eq!(TimeOfDay::parse("09:05").map(|t| t.seconds()), Some(32_700));
        assert_eq!(
            TimeOfDay::parse("23:59").map(|t| t.to_string()),
            Some("23:59".into())
        );
        for bad in ["24:00", "9:00", "09:60", "09-00", "0900", "+9:00", ""] {
            assert!(TimeOfDay::parse(bad).is_none(), "{bad}");
        }
        assert!(Date::from_days_since_epoch(-1).is_none());
    }
}
