//! The campaign's calendar on the real rig: which day is due today on the lab's clock, which
//! days were missed, which comes next, and what running a day off its date does to the
//! culture ages. Pure: the session and `campaign status` hand it the instant to judge at (their
//! clock's), never the wall clock.
//!
//! The rules a collect session follows (the simulated rig runs its days back to back in
//! simulated time instead):
//!
//! - without `--day`, the day whose date is today in the campaign's time zone runs, and the
//!   session stops when that day is done; no day today runs nothing (and says which day is
//!   next and which are overdue);
//! - `--day N` runs day N whatever the date: a missed day late, a future day early; either way
//!   the trials carry the date they ran on and the culture ages of that date, not the plan's.

use crate::campaign::{Date, TimeOfDay, Zone};
use scensory_labeling::Timestamp;
use serde::Serialize;

/// One campaign day as the calendar sees it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Day {
    /// Day, 1-based.
    pub day: u32,
    /// Its planned date.
    pub date: Date,
    /// Its first trial's planned start.
    #[serde(rename = "start_ns", serialize_with = "as_ns")]
    pub start: Timestamp,
    /// Trials planned that day.
    pub trials: usize,
    /// Of them, not yet done.
    pub remaining: usize,
}

fn as_ns<S: serde::Serializer>(t: &Timestamp, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_u64(t.as_ns())
}

/// A day named in an outlook: when it was or is planned, and what is left of it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DayRef {
    /// Day, 1-based.
    pub day: u32,
    /// Its planned date.
    pub date: Date,
    /// Its planned start on the lab's clock.
    pub start: TimeOfDay,
    /// Trials not yet done.
    pub remaining: usize,
}

/// Where a campaign stands on the calendar at an instant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outlook {
    /// The lab's date then.
    pub today: Date,
    /// The campaign's time zone.
    pub time_zone: Zone,
    /// The day planned for today, done or not.
    pub planned_today: Option<u32>,
    /// The day planned for today, if it has trials left.
    pub due: Option<u32>,
    /// Days before today with trials left: missed, to be run late with `--day`.
    pub overdue: Vec<DayRef>,
    /// The first day after today with trials left.
    pub next: Option<DayRef>,
}

impl Outlook {
    /// The outlook of `days` (in day order) at instant `now` on `zone`'s clocks.
    pub fn at(days: &[Day], zone: &Zone, now: Timestamp) -> Self {
        let (today, _) = zone.local(now);
        let left = |d: &&Day| d.remaining > 0;
        let reference = |d: &Day| DayRef {
            day: d.day,
            date: d.date,
            start: zone.local(d.start).1,
            remaining: d.remaining,
        };
        Self {
            today,
            time_zone: zone.clone(),
            planned_today: days.iter().find(|d| d.date == today).map(|d| d.day),
            due: days
                .iter()
                .filter(left)
                .find(|d| d.date == today)
                .map(|d| d.day),
            overdue: days
                .iter()
                .filter(left)
                .filter(|d| d.date < today)
                .map(reference)
                .collect(),
            next: days
                .iter()
                .filter(left)
                .find(|d| d.date > today)
                .map(reference),
        }
    }
}

/// How far a trial runs off its planned date: the date it runs on and the culture age then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffPlan {
    /// The date it runs on (the lab's).
    pub date: Date,
    /// Days after the planned date (negative: early).
    pub days: i64,
}

impl OffPlan {
    /// A trial planned for `planned` that starts at `now` on `zone`'s clocks.
    pub fn of(planned: &Date, zone: &Zone, now: Timestamp) -> Self {
        let (date, _) = zone.local(now);
        Self {
            date,
            days: date.days_since(planned),
        }
    }

    /// The culture age on the day it runs, from the planned one.
    pub fn culture_age(&self, planned_days: Option<f64>) -> Option<f64> {
        planned_days.map(|a| a + self.days as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn date(text: &str) -> Date {
        Date::parse(text).unwrap_or_else(|| panic!("{text}"))
    }

    fn berlin() -> Zone {
        Zone::parse("Europe/Berlin").unwrap_or_else(|| panic!("Europe/Berlin"))
    }

    fn at(zone: &Zone, d: &str, h: u8) -> Timestamp {
        zone.instant(
            &date(d),
            &TimeOfDay::new(h, 0).unwrap_or_else(|| panic!("{h}")),
        )
    }

    /// Three days at 09:00 Berlin time from 2026-12-20; `left[i]` trials left of 2 on day i+1.
    fn days(left: [usize; 3]) -> Vec<Day> {
        let z = berlin();
        ["2026-12-20", "2026-12-21", "2026-12-22"]
            .iter()
            .zip(left)
            .enumerate()
            .map(|(i, (d, remaining))| Day {
                day: i as u32 + 1,
                date: date(d),
                start: at(&z, d, 9),
                trials: 2,
                remaining,
            })
            .collect()
    }

    #[test]
    fn today_is_the_labs_date_not_utcs() {
        let z = berlin();
        // 2026-12-20 23:30 UTC is already the 21st in Berlin.
        let late = date("2026-12-20").midnight().plus_s(23.5 * 3600.0);
        let o = Outlook::at(&days([2, 2, 2]), &z, late);
        assert_eq!(o.today, date("2026-12-21"));
        assert_eq!(o.due, Some(2));
    }

    #[test]
    fn a_missed_day_is_overdue_and_the_next_is_named_with_its_start() {
        let z = berlin();
        let o = Outlook::at(&days([2, 2, 2]), &z, at(&z, "2026-12-21", 8));
        assert_eq!(o.due, Some(2));
        assert_eq!(o.overdue.len(), 1);
        assert_eq!((o.overdue[0].day, o.overdue[0].remaining), (1, 2));
        let next = o.next.unwrap_or_else(|| panic!("a next day"));
        assert_eq!(
            (next.day, next.date, next.start.to_string()),
            (3, date("2026-12-22"), "09:00".into())
        );
    }

    #[test]
    fn a_done_day_is_neither_due_nor_overdue() {
        let z = berlin();
        let o = Outlook::at(&days([0, 0, 1]), &z, at(&z, "2026-12-21", 15));
        assert_eq!(
            (o.planned_today, o.due, o.overdue.len()),
            (Some(2), None, 0)
        );
        assert_eq!(o.next.map(|n| n.day), Some(3));
        // After the campaign's last day with nothing left: nothing at all.
        let o = Outlook::at(&days([0, 0, 0]), &z, at(&z, "2026-12-30", 9));
        assert_eq!((o.due, o.overdue.len(), o.next), (None, 0, None));
        // Before it starts: the first day is next.
        let o = Outlook::at(&days([2, 2, 2]), &z, at(&z, "2026-12-01", 9));
        assert_eq!((o.due, o.next.map(|n| n.day)), (None, Some(1)));
    }

    #[test]
    fn a_day_run_off_its_date_carries_that_dates_culture_age() {
        let z = berlin();
        let late = OffPlan::of(&date("2026-12-20"), &z, at(&z, "2026-12-22", 10));
        assert_eq!((late.date, late.days), (date("2026-12-22"), 2));
        assert_eq!(late.culture_age(Some(13.0)), Some(15.0));
        assert_eq!(late.culture_age(None), None);
        let early = OffPlan::of(&date("2026-12-22"), &z, at(&z, "2026-12-21", 10));
        assert_eq!(early.days, -1);
        assert_eq!(early.culture_age(Some(9.0)), Some(8.0));
    }
}
