//! The real rig's calendar, on the twin's devices behind the real-rig backend with an injected
//! clock (no wall time): without `--day` a session runs the day whose date is today in the
//! campaign's time zone and stops; a future day is not run unasked; a missed day is reported
//! and run late with `--day`, and its journal and recording carry the date it ran on and that
//! date's culture age, not the plan's; a future day run early with `--day` says so too.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_arm::Joints;
use scensory_collector::campaign::{self, Campaign, CampaignPlan, Date, TimeOfDay};
use scensory_collector::journal::{self, Record};
use scensory_collector::session::{self, Backend, Ended, Options, SessionEvent, Summary};
use scensory_dataset::recording::Recording;
use scensory_labeling::Timestamp;
use scensory_rig::clock::SimClock;
use scensory_rig::{Arm, ArmState, ArrayLink, Devices, RigError};
use scensory_sim::SimRig;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

/// Three days in Berlin from 2026-12-20, one trial each at 09:00, a culture from 2026-12-01
/// (planned ages 19, 20 and 21 days).
fn campaign(dir: &Path) -> Campaign {
    let rig = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/rig.toml");
    let text = format!(
        r#"
[campaign]
name = "calendar"
rig = "{}"
seed = 7
start_date = "2026-12-20"
time_zone = "Europe/Berlin"

[[species]]
id = "p513"
name = "Penicillium sp. 513"
samples = [{{ id = "p513-a", cultured = "2026-12-01" }}]

[schedule]
days = 3
trials_per_day = 1
start_times = ["09:00"]

[trial]
generator = "list"
points = [{{ p_in_bed_m = [0.95, 0.55, 0.25] }}]
dwell_s = [5.0, 5.0]
seed = 3

[purge]
min_s = 30.0
max_s = 300.0
extend_s = 30.0

[baseline]
window_s = 10.0
hold_s = 2.0
timeout_s = 300.0
"#,
        rig.display()
    );
    let path = dir.join("campaign.toml");
    std::fs::write(&path, text).unwrap();
    Campaign::load(&path).unwrap()
}

/// 10:00 in Berlin on `date`.
fn berlin_morning(c: &Campaign, date: &str) -> Timestamp {
    c.time_zone
        .instant(&Date::parse(date).unwrap(), &TimeOfDay::new(10, 0).unwrap())
}

/// A session on the twin's devices behind the real-rig backend, its clock at `now`; the
/// summary and the off-plan warnings it gave.
fn collect_at(
    c: &Campaign,
    plan: &CampaignPlan,
    out: &Path,
    now: Timestamp,
    day: Option<u32>,
) -> (Summary, Vec<SessionEvent>) {
    let clock = SimClock::new(now);
    let sim = SimRig::new(&c.rig, c.sim.clone(), c.seed, clock.clone()).unwrap();
    let mut devices = Devices {
        arm: Box::new(sim.arm()),
        arrays: sim
            .arrays()
            .unwrap()
            .into_iter()
            .map(|l| Box::new(l) as Box<dyn ArrayLink>)
            .collect(),
        fan: Box::new(sim.fan()),
        operator: Box::new(sim.operator()),
    };
    devices.arm.set_torque(true).unwrap();
    let mut warnings = Vec::new();
    let summary = session::collect(
        c,
        plan,
        out,
        Backend::Devices {
            devices,
            clock: &clock,
        },
        Options {
            resume: out.join("journal.jsonl").exists(),
            day,
            ..Options::default()
        },
        &AtomicBool::new(false),
        &mut |e| {
            if matches!(e, SessionEvent::OffPlan { .. }) {
                warnings.push(e);
            }
        },
    )
    .unwrap();
    (summary, warnings)
}

/// The twin's arm, noting every torque command it is given.
struct TorqueSpy<A> {
    arm: A,
    torque: Arc<Mutex<Vec<bool>>>,
}

impl<A: Arm> Arm for TorqueSpy<A> {
    fn move_to(&mut self, target: Joints, duration_s: f64, accel_s: f64) -> Result<(), RigError> {
        self.arm.move_to(target, duration_s, accel_s)
    }
    fn state(&mut self) -> Result<ArmState, RigError> {
        self.arm.state()
    }
    fn set_torque(&mut self, on: bool) -> Result<(), RigError> {
        self.torque.lock().unwrap().push(on);
        self.arm.set_torque(on)
    }
}

/// The torque commands a real-rig session at `now` (no `--day`) gives the arm, and its summary.
fn torque_at(
    c: &Campaign,
    plan: &CampaignPlan,
    out: &Path,
    now: Timestamp,
) -> (Vec<bool>, Summary) {
    let clock = SimClock::new(now);
    let sim = SimRig::new(&c.rig, c.sim.clone(), c.seed, clock.clone()).unwrap();
    let torque = Arc::new(Mutex::new(Vec::new()));
    let devices = Devices {
        arm: Box::new(TorqueSpy {
            arm: sim.arm(),
            torque: torque.clone(),
        }),
        arrays: sim
            .arrays()
            .unwrap()
            .into_iter()
            .map(|l| Box::new(l) as Box<dyn ArrayLink>)
            .collect(),
        fan: Box::new(sim.fan()),
        operator: Box::new(sim.operator()),
    };
    let backend = Backend::Devices {
        devices,
        clock: &clock,
    };
    let options = Options {
        resume: out.join("journal.jsonl").exists(),
        ..Options::default()
    };
    let s = session::collect(
        c,
        plan,
        out,
        backend,
        options,
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .unwrap();
    let calls = torque.lock().unwrap().clone();
    (calls, s)
}

#[test]
fn a_date_with_nothing_due_leaves_the_arm_untouched_and_a_due_day_holds_it() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path());
    let plan = campaign::plan(&c).unwrap();
    let out = dir.path().join("run");
    // The day before day 1: nothing runs, and the arm is never torqued for it.
    let (calls, s) = torque_at(&c, &plan, &out, berlin_morning(&c, "2026-12-19"));
    assert_eq!((s.day, s.completed.len()), (None, 0), "{s:?}");
    assert!(
        calls.is_empty(),
        "torque commands on a day with nothing due: {calls:?}"
    );
    // Day 1's date: the arm is held for the day's trial.
    let (calls, s) = torque_at(&c, &plan, &out, berlin_morning(&c, "2026-12-20"));
    assert_eq!((s.day, s.completed.len()), (Some(1), 1), "{s:?}");
    assert_eq!(calls.first(), Some(&true), "{calls:?}");
}

/// A `started` record: trial, date, culture age, days off plan.
type Started = (String, Option<String>, Option<f64>, Option<i64>);

/// The `started` records of `out`'s journal.
fn started(out: &Path) -> Vec<Started> {
    let (entries, _) = journal::read(&out.join("journal.jsonl")).unwrap();
    entries
        .into_iter()
        .filter_map(|e| match e.record {
            Record::Started {
                trial,
                date,
                culture_age_days,
                days_off_plan,
                ..
            } => Some((trial, date, culture_age_days, days_off_plan)),
            _ => None,
        })
        .collect()
}

fn recording(out: &Path, trial: &str) -> PathBuf {
    out.join("recordings").join(format!("{trial}.mcap"))
}

#[test]
fn days_start_at_the_labs_nine_oclock() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path());
    let plan = campaign::plan(&c).unwrap();
    // 09:00 CET is 08:00 UTC.
    let day1 = Date::parse("2026-12-20").unwrap();
    assert_eq!(plan.days[0].start, TimeOfDay::new(8, 0).unwrap().on(&day1));
    let json = serde_json::to_value(&plan).unwrap();
    assert_eq!(json["time_zone"], "Europe/Berlin");
}

#[test]
fn today_runs_alone_a_future_day_waits_and_a_missed_day_runs_late_with_its_true_age() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path());
    let plan = campaign::plan(&c).unwrap();
    let out = dir.path().join("run");

    // Day 1's date: day 1 runs, and only day 1; the next day is named.
    let (s, warned) = collect_at(&c, &plan, &out, berlin_morning(&c, "2026-12-20"), None);
    assert_eq!(
        (s.day, s.completed.len(), s.ended),
        (Some(1), 1, Ended::DayDone),
        "{s:?}"
    );
    assert!(warned.is_empty());
    let cal = s.calendar.clone().unwrap();
    let next = cal.next.unwrap();
    assert_eq!(
        (next.day, next.date.to_string(), next.start.to_string()),
        (2, "2026-12-21".into(), "09:00".into())
    );
    assert!(cal.overdue.is_empty());
    assert_eq!(
        started(&out),
        vec![(
            "d01-s01".into(),
            Some("2026-12-20".into()),
            Some(19.0),
            None
        )]
    );

    // The same date again: day 2 is in the future and is not run unasked.
    let (s, _) = collect_at(&c, &plan, &out, berlin_morning(&c, "2026-12-20"), None);
    assert_eq!((s.day, s.completed.len()), (None, 0), "{s:?}");
    let cal = s.calendar.unwrap();
    assert_eq!(
        (cal.planned_today, cal.due),
        (Some(1), None),
        "today's day is done"
    );
    assert_eq!(cal.next.unwrap().day, 2);

    // Day 3's date, day 2 missed: day 3 runs, day 2 is reported overdue.
    let (s, warned) = collect_at(&c, &plan, &out, berlin_morning(&c, "2026-12-22"), None);
    assert_eq!(
        (s.day, s.completed.clone()),
        (Some(3), vec!["d03-s01".to_string()])
    );
    assert!(warned.is_empty());
    let cal = s.calendar.unwrap();
    assert_eq!(
        cal.overdue.iter().map(|o| o.day).collect::<Vec<_>>(),
        vec![2]
    );
    assert_eq!(cal.next, None);

    // Day 2 run late on day 3's date: the journal and the recording carry 2026-12-22 and the
    // age of that date (21 days), not the plan's 2026-12-21 and 20.
    let (s, warned) = collect_at(&c, &plan, &out, berlin_morning(&c, "2026-12-22"), Some(2));
    assert_eq!(
        (s.day, s.completed.len(), s.ended),
        (Some(2), 1, Ended::Finished),
        "{s:?}"
    );
    assert_eq!(s.days_off_plan, Some(1));
    assert!(
        matches!(
            warned.as_slice(),
            [SessionEvent::OffPlan {
                day: 2,
                days: 1,
                ..
            }]
        ),
        "{warned:?}"
    );
    let late = started(&out).pop().unwrap();
    assert_eq!(
        late,
        (
            "d02-s01".into(),
            Some("2026-12-22".into()),
            Some(21.0),
            Some(1)
        )
    );
    let trial = Recording::read(&recording(&out, "d02-s01"))
        .unwrap()
        .trial
        .unwrap();
    assert_eq!(trial.date.as_deref(), Some("2026-12-22"));
    assert_eq!(trial.culture_age_days, Some(21.0));
    assert_eq!(trial.day, 2);
    // A trial run on its date says so too.
    let on_time = Recording::read(&recording(&out, "d03-s01"))
        .unwrap()
        .trial
        .unwrap();
    assert_eq!(
        (on_time.date.as_deref(), on_time.culture_age_days),
        (Some("2026-12-22"), Some(21.0))
    );

    // And `campaign status` at that date: nothing overdue, nothing next.
    let status = session::status(&out)
        .unwrap()
        .at(berlin_morning(&c, "2026-12-22"));
    let cal = status.calendar.unwrap();
    assert!(cal.overdue.is_empty() && cal.next.is_none() && cal.due.is_none());
}

#[test]
fn a_future_day_run_early_is_younger_than_planned_and_status_shows_what_is_overdue() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path());
    let plan = campaign::plan(&c).unwrap();
    let out = dir.path().join("run");
    // On day 1's date, day 3 asked for: it runs two days early, its culture two days younger.
    let (s, warned) = collect_at(&c, &plan, &out, berlin_morning(&c, "2026-12-20"), Some(3));
    assert_eq!((s.completed.len(), s.days_off_plan), (1, Some(-2)), "{s:?}");
    assert!(matches!(
        warned.as_slice(),
        [SessionEvent::OffPlan {
            day: 3,
            days: -2,
            ..
        }]
    ));
    let trial = Recording::read(&recording(&out, "d03-s01"))
        .unwrap()
        .trial
        .unwrap();
    assert_eq!(
        (trial.date.as_deref(), trial.culture_age_days),
        (Some("2026-12-20"), Some(19.0))
    );

    // Two days later nothing ran on days 1 and 2: both overdue; nothing is next.
    let status = session::status(&out)
        .unwrap()
        .at(berlin_morning(&c, "2026-12-22"));
    let cal = status.calendar.unwrap();
    assert_eq!(
        cal.overdue
            .iter()
            .map(|o| (o.day, o.remaining))
            .collect::<Vec<_>>(),
        vec![(1, 1), (2, 1)]
    );
    assert_eq!((cal.due, cal.next), (None, None));
    assert_eq!(status.time_zone.name(), "Europe/Berlin");
}

#[test]
fn a_time_zone_the_database_lacks_is_named_with_its_field() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path());
    let bad = c.campaign_toml.replace("Europe/Berlin", "Europe/Atlantis");
    let e = Campaign::from_toml(&bad, &dir.path().join("campaign.toml")).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("campaign.time_zone") && text.contains("Europe/Atlantis"),
        "{text}"
    );
}
