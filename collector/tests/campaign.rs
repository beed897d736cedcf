//! Campaign files and their expansion: the examples load and plan, plans are deterministic,
//! species orders are balanced, dates and culture ages are right, and a bad campaign is refused
//! with every problem named at once.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_collector::CollectorError;
use scensory_collector::campaign::{Campaign, Date, Generator, Order, TrialSlot, plan};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// A campaign around `body` (species, schedule and the rest), on the example rig.
fn campaign_text(body: &str) -> String {
    let rig = examples().join("rig.toml");
    format!(
        "[campaign]\nname = \"t\"\nrig = {:?}\nseed = 3\nstart_date = \"2026-12-14\"\n{body}",
        rig.display().to_string()
    )
}

const THREE: &str = r#"
[[species]]
id = "a"
samples = [{ id = "a1", cultured = "2026-12-01" }, { id = "a2" }]
[[species]]
id = "b"
samples = [{ id = "b1" }]
[[species]]
id = "c"
samples = [{ id = "c1" }]
"#;

fn from_text(text: &str) -> Result<Campaign, CollectorError> {
    Campaign::from_toml(text, Path::new("/nowhere/campaign.toml"))
}

fn slots(body: &str) -> Vec<TrialSlot> {
    from_text(&campaign_text(body)).unwrap().slots().unwrap()
}

fn problems(e: CollectorError) -> Vec<(String, String)> {
    match e {
        CollectorError::Campaign { problems, .. } => {
            problems.into_iter().map(|p| (p.field, p.message)).collect()
        }
        other => panic!("expected a campaign error, got {other}"),
    }
}

/// `[species][day or slot]` counts over species a, b, c.
fn table(slots: &[TrialSlot], by: impl Fn(&TrialSlot) -> u32, n: usize) -> Vec<Vec<usize>> {
    let mut t = vec![vec![0; n]; 3];
    for s in slots {
        let sp = ["a", "b", "c"]
            .iter()
            .position(|x| *x == s.species)
            .unwrap();
        t[sp][by(s) as usize - 1] += 1;
    }
    t
}

#[test]
fn counterbalanced_three_by_three_is_a_latin_square() {
    let s = slots(&format!(
        "{THREE}[schedule]\ndays = 3\ntrials_per_day = 3\norder = \"counterbalanced\"\n"
    ));
    assert_eq!(s.len(), 9);
    assert_eq!(table(&s, |t| t.day, 3), vec![vec![1; 3]; 3]);
    assert_eq!(table(&s, |t| t.slot, 3), vec![vec![1; 3]; 3]);
    let ids: Vec<&str> = s.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(&ids[..4], ["d01-s01", "d01-s02", "d01-s03", "d02-s01"]);
    assert!(s.iter().enumerate().all(|(i, t)| t.index == i));
}

#[test]
fn blocked_and_random_are_balanced() {
    for order in ["blocked", "random"] {
        let s = slots(&format!(
            "{THREE}[schedule]\ndays = 3\ntrials_per_day = 6\norder = \"{order}\"\n"
        ));
        assert_eq!(table(&s, |t| t.day, 3), vec![vec![2; 3]; 3], "{order}");
    }
    // Blocked: contiguous blocks, the first block rotating.
    let s = slots(&format!(
        "{THREE}[schedule]\ndays = 3\ntrials_per_day = 6\norder = \"blocked\"\n"
    ));
    let day = |d: u32| -> Vec<&str> {
        s.iter()
            .filter(|t| t.day == d)
            .map(|t| t.species.as_str())
            .collect()
    };
    assert_eq!(day(1), ["a", "a", "b", "b", "c", "c"]);
    assert_eq!(day(2), ["b", "b", "c", "c", "a", "a"]);
    // Extra slots rotate: 4 trials a day over 3 species keep totals within one every day.
    for order in ["counterbalanced", "blocked", "random"] {
        let s = slots(&format!(
            "{THREE}[schedule]\ndays = 3\ntrials_per_day = 4\norder = \"{order}\"\n"
        ));
        let t = table(&s, |t| t.day, 3);
        let totals: Vec<usize> = t.iter().map(|r| r.iter().sum()).collect();
        assert_eq!(totals, vec![4, 4, 4], "{order}: {t:?}");
    }
}

#[test]
fn samples_round_robin_culture_ages_and_overrides() {
    let s = slots(&format!(
        "{THREE}[schedule]\ndays = 4\ntrials_per_day = 3\nspecies = [\"a\"]\n\
         [[trials]]\nday = 4\nslot = 3\nspecies = \"b\"\n"
    ));
    let a: Vec<(&str, Option<f64>)> = s
        .iter()
        .filter(|t| t.species == "a")
        .map(|t| (t.sample.as_str(), t.culture_age_days))
        .collect();
    // Cultured 2026-12-01; day 1 is 2026-12-14.
    assert_eq!(
        &a[..4],
        [
            ("a1", Some(13.0)),
            ("a2", None),
            ("a1", Some(13.0)),
            ("a2", None)
        ]
    );
    assert_eq!(a[6], ("a1", Some(15.0)));
    let last = s.last().unwrap();
    assert_eq!((last.id.as_str(), last.species.as_str()), ("d04-s03", "b"));
    assert_eq!(last.date, Date::parse("2026-12-17").unwrap());
    // Seeds derive from the index only.
    assert_ne!(s[0].seed, s[1].seed);
}

#[test]
fn dates_by_hand() {
    let d = Date::parse("2026-12-14").unwrap();
    assert_eq!(d.days_since_epoch(), 20_801);
    assert_eq!(d.midnight().as_ns(), 20_801 * 86_400 * 1_000_000_000);
    assert_eq!(d.to_string(), "2026-12-14");
    let leap = Date::parse("2028-02-29").unwrap();
    assert_eq!(leap.plus_days(1).unwrap().to_string(), "2028-03-01");
    assert_eq!(
        Date::parse("2027-03-01")
            .unwrap()
            .days_since(&Date::parse("2027-02-28").unwrap()),
        1
    );
    assert!(Date::parse("2027-02-29").is_none());
}

#[test]
fn the_sim_example_loads_and_plans() {
    let c = Campaign::load(&examples().join("campaign-sim.toml")).unwrap();
    assert_eq!(c.rig_file, examples().join("rig.toml"));
    assert!(c.campaign_toml.contains("sim-demo") && c.rig_toml.contains("[[arrays]]"));
    assert_eq!(c.trial.generator, Generator::Stratified { waypoints: 4 });
    assert_eq!(c.schedule.order, Order::Counterbalanced);
    assert_eq!(c.purge.min_s, 300.0);
    let p = plan(&c).unwrap();
    assert_eq!(p.trials.len(), 6);
    for t in &p.trials {
        assert_eq!(t.plan.waypoints.len(), 4, "{}", t.slot.id);
        assert_eq!(t.plan.legs.len(), 5, "{}", t.slot.id);
        assert_eq!(t.dwell_s.len(), 4);
        assert!(t.dwell_s.iter().all(|d| (10.0..=20.0).contains(d)));
        let e = t.estimate;
        let moves = t.plan.total_move_s();
        let sum = e.purge_s + e.baseline_s + e.load_s + e.present_s + e.unload_s;
        assert!((e.total_s - sum).abs() < 1e-9);
        assert!(
            (e.present_s + e.unload_s - moves - t.dwell_s.iter().sum::<f64>() - 30.0).abs() < 1e-9
        );
        let prompt = c.operator.load_text(&t.slot);
        assert!(
            prompt.contains(&t.slot.sample) && prompt.contains(&t.slot.species_name),
            "{prompt}"
        );
    }
    // Three species in three slots: each once per day and once per slot.
    assert_eq!(p.balance.by_day, vec![vec![1, 1]; 3]);
    // Two days of Williams rows 0 and 1: no species twice in a slot.
    for row in &p.balance.by_slot {
        assert_eq!(row.iter().sum::<usize>(), 2);
        assert!(row.iter().all(|&n| n <= 1), "{:?}", p.balance.by_slot);
    }
    // Day 2 starts at 13:30 UTC.
    let day2 = Date::parse("2026-12-15").unwrap().midnight().as_ns();
    assert_eq!(
        p.days[1].start.as_ns(),
        day2 + (13 * 3600 + 30 * 60) * 1_000_000_000
    );
    // Trials of the campaign draw different waypoints from its one pool.
    assert_ne!(p.trials[0].plan.waypoints, p.trials[1].plan.waypoints);
}

#[test]
fn plans_are_byte_identical() {
    let c = Campaign::load(&examples().join("campaign-sim.toml")).unwrap();
    let a = serde_json::to_string(&plan(&c).unwrap()).unwrap();
    let b = serde_json::to_string(&plan(&c).unwrap()).unwrap();
    assert_eq!(a, b);
    assert!(a.contains("\"start_ns\":"));
}

#[test]
fn the_rig_example_loads_and_plans() {
    let c = Campaign::load(&examples().join("campaign.toml")).unwrap();
    assert_eq!(c.schedule.trial_count(), 50);
    let start = Instant::now();
    let p = plan(&c).unwrap();
    eprintln!(
        "planned {} trials of examples/campaign.toml in {:.2} s",
        p.trials.len(),
        start.elapsed().as_secs_f64()
    );
    assert!(p.trials.iter().all(|t| t.plan.waypoints.len() == 6));
    // Five species, ten slots a day, five days: twice a day each, once per slot.
    assert_eq!(p.balance.by_day, vec![vec![2; 5]; 5]);
    assert_eq!(p.balance.by_slot, vec![vec![1; 10]; 5]);
    // Two plates each, used in turn.
    let a = p
        .trials
        .iter()
        .filter(|t| t.slot.sample == "x510-a")
        .count();
    assert_eq!(a, 5);

    // Balanced across the campaign, not trial by trial: each testbed quadrant (the multi-array
    // labels' bins) holds 20-30 % of the 300 waypoints, and of each species' 60.
    let cov = &p.coverage;
    assert_eq!(cov.campaign.waypoints, 300);
    assert!(cov.unreachable.is_empty(), "{:?}", cov.unreachable);
    for counts in cov.species.iter().chain([&cov.campaign]) {
        let n = counts.waypoints as f64;
        for (bin, &k) in counts.testbed_bins.iter().enumerate() {
            let share = k as f64 / n;
            assert!(
                (0.2..=0.3).contains(&share),
                "{} quadrant {bin}: {k} of {n}",
                counts.species
            );
        }
    }
    // Every array's every bin and slice is used by every species.
    for counts in &cov.species {
        for a in &counts.arrays {
            assert!(
                a.bins.iter().chain(&a.slices).all(|&k| k >= 3),
                "{} {a:?}",
                counts.species
            );
        }
    }
}

#[test]
fn a_bad_campaign_names_every_problem_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    std::fs::write(
        &file,
        r#"
[campaign]
name = "bad"
rig = "../nope.toml"
start_date = "2026-12-14"

[[species]]
id = "p513"
samples = [{ id = "p513-a" }]

[[species]]
id = "x510"
samples = [{ id = "x510-a" }]

[schedule]
days = 2
trials_per_day = 2
species = ["p513", "x510", "foo"]

[[trials]]
day = 2
slot = 1
species = "p513"
sample = "x"

[trial]
generator = "list"
points = [
    { p_in_bed_m = [0.95, 0.55, 0.25] },
    { p_in_bed_m = [0.75, 0.75, 0.25], dwell_s = 700.0 },
    { p_in_bed_m = [-0.20, 0.50, 0.25] },
]
"#,
    )
    .unwrap();
    let p = problems(Campaign::load(&file).unwrap_err());
    let fields: Vec<&str> = p.iter().map(|(f, _)| f.as_str()).collect();
    for want in [
        "campaign.rig",
        "schedule.species[2]",
        "trials[0].sample",
        "trial.points[1].dwell_s",
        "trial.points[2].p_in_bed_m",
    ] {
        assert!(fields.contains(&want), "{want} missing from {p:#?}");
    }
    assert_eq!(p.len(), 5, "{p:#?}");
    let msg = |f: &str| &p.iter().find(|(x, _)| x == f).unwrap().1;
    assert!(msg("campaign.rig").contains("../nope.toml does not exist"));
    assert!(msg("schedule.species[2]").contains("unknown species `foo` (known: p513, x510)"));
    assert!(msg("trials[0].sample").contains("unknown sample `x` of species `p513`"));
}

#[test]
fn unreachable_list_points_are_named_once() {
    // On the real rig: a point far beyond the arm's reach and one inside an array's keep-out box.
    let text = campaign_text(&format!(
        "{THREE}[schedule]\ndays = 2\ntrials_per_day = 3\n[trial]\ngenerator = \"list\"\n\
         points = [{{ p_in_bed_m = [0.95, 0.55, 0.25] }}, {{ p_in_bed_m = [0.10, 0.10, 0.30] }},\n\
         {{ p_in_bed_m = [1.15, 0.50, 0.20] }}]\n"
    ));
    let p = problems(from_text(&text).unwrap_err());
    let fields: Vec<&str> = p.iter().map(|(f, _)| f.as_str()).collect();
    assert_eq!(fields, ["trial.points[1]", "trial.points[2]"], "{p:#?}");
    assert!(
        p.iter().all(|(_, m)| m.starts_with("unreachable: ")),
        "{p:#?}"
    );
}

#[test]
fn list_campaigns_plan_the_same_route_every_trial() {
    let text = campaign_text(&format!(
        "{THREE}[schedule]\ndays = 1\ntrials_per_day = 3\n[trial]\ngenerator = \"list\"\n\
         points = [{{ p_in_bed_m = [0.95, 0.55, 0.25], dwell_s = 12.5 }},\n\
         {{ p_in_bed_m = [0.75, 0.72, 0.20] }}, {{ p_in_bed_m = [0.75, 0.30, 0.25] }}]\n"
    ));
    let p = plan(&from_text(&text).unwrap()).unwrap();
    assert_eq!(p.trials.len(), 3);
    assert_eq!(p.trials[0].plan, p.trials[2].plan);
    for t in &p.trials {
        let i = t
            .plan
            .waypoints
            .iter()
            .position(|w| w.p_in_bed_m == [0.95, 0.55, 0.25])
            .unwrap();
        assert_eq!(t.dwell_s[i], 12.5);
    }
    assert_ne!(p.trials[0].dwell_s, p.trials[1].dwell_s);
}

#[test]
fn semantic_checks_name_their_fields() {
    let text = campaign_text(
        r#"
[[species]]
id = "a"
samples = [{ id = "a1", cultured = "2026-12-20" }, { id = "a1" }]
[[species]]
id = "a"
samples = [{ id = "b1", cultured = "2026-02-30" }]
[schedule]
days = 2
trials_per_day = 2
start_times = ["09:00", "25:00", "10:00"]
[[trials]]
day = 3
slot = 1
species = "zz"
[trial]
dwell_s = [20.0, 10.0]
spacing_m = 0.1
[purge]
min_s = 600.0
max_s = 300.0
[baseline]
window_s = 30.0
hold_s = 10.0
timeout_s = 20.0
mox = { std = -1.0 }
[operator]
load = "Mount {plate}"
"#,
    );
    let p = problems(from_text(&text).unwrap_err());
    let fields: Vec<&str> = p.iter().map(|(f, _)| f.as_str()).collect();
    for want in [
        "species[0].samples[1].id",
        "species[1].id",
        "species[1].samples[0].cultured",
        "schedule.start_times[1]",
        "schedule.start_times",
        "trials[0].day",
        "trials[0].species",
        "trial.dwell_s",
        "trial.spacing_m",
        "purge.max_s",
        "baseline.timeout_s",
        "baseline.mox.std",
        "operator.load",
    ] {
        assert!(fields.contains(&want), "{want} missing from {p:#?}");
    }
}

#[test]
fn culture_dates_after_the_first_trial_are_refused() {
    let text = campaign_text(
        r#"
[[species]]
id = "a"
samples = [{ id = "a1" }, { id = "a2", cultured = "2026-12-15" }]
[schedule]
days = 2
trials_per_day = 2
"#,
    );
    // a2 is first used in d01-s02, on 2026-12-14.
    let p = problems(from_text(&text).unwrap_err());
    assert_eq!(p.len(), 1, "{p:#?}");
    assert_eq!(p[0].0, "species[0].samples[1].cultured");
    assert!(p[0].1.contains("d01-s02"), "{}", p[0].1);
}

#[test]
fn syntax_and_type_errors_name_the_file_and_line() {
    let text = campaign_text(
        "[[species]]\nid = \"a\"\nsamples = [{ id = \"a1\" }]\n[schedule]\ndays = \"two\"\ntrials_per_day = 1\n",
    );
    match from_text(&text).unwrap_err() {
        CollectorError::Parse { file, message } => {
            assert_eq!(file, Path::new("/nowhere/campaign.toml"));
            assert!(message.contains("line 10"), "{message}");
        }
        other => panic!("expected a parse error, got {other}"),
    }
    let text = campaign_text("colour = 1\n");
    let e = from_text(&text).unwrap_err().to_string();
    assert!(e.contains("colour"), "{e}");
}
