//! The run engine and collect sessions on the simulated testbed: every phase recorded, no
//! `present` before the baseline gate passed on all six arrays (recomputed here from the
//! recorded samples), the timeout policies, a safe stop and its resume, and byte-identical
//! recordings for the same campaign.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_collector::campaign::{self, Campaign, CampaignPlan};
use scensory_collector::engine::{EngineEvent, Phase};
use scensory_collector::journal::{self, Record, Standing};
use scensory_collector::session::{self, Backend, Ended, Options, SessionEvent, Summary};
use scensory_dataset::recording::Recording;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

fn rig_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/rig.toml")
}

/// A small campaign: one day, `trials` trials of two species, two waypoints each.
fn campaign(dir: &Path, trials: u32, baseline: &str, purge: &str) -> Campaign {
    let text = format!(
        r#"
[campaign]
name = "engine-test"
rig = "{rig}"
seed = 5
start_date = "2026-12-14"

[[species]]
id = "p513"
name = "Penicillium sp. 513"
samples = [{{ id = "p513-a", cultured = "2026-12-01" }}]

[[species]]
id = "x510"
name = "Xylaria cubensis 510"
samples = [{{ id = "x510-a" }}]

[schedule]
days = 1
trials_per_day = {trials}
start_times = ["09:00"]

[trial]
generator = "list"
points = [{{ p_in_bed_m = [0.95, 0.55, 0.25] }}, {{ p_in_bed_m = [0.75, 0.3, 0.25] }}]
dwell_s = [10.0, 12.0]
seed = 3

[purge]
{purge}

[baseline]
{baseline}
"#,
        rig = rig_path().display()
    );
    let path = dir.join("campaign.toml");
    std::fs::write(&path, text).unwrap();
    Campaign::load(&path).unwrap()
}

const PURGE: &str = "min_s = 90.0\nmax_s = 600.0\nextend_s = 60.0";
const GATE: &str = "window_s = 20.0\nhold_s = 5.0\ntimeout_s = 400.0";

fn run(
    c: &Campaign,
    plan: &CampaignPlan,
    out: &Path,
    options: Options,
    stop: &AtomicBool,
    mut on: impl FnMut(&SessionEvent),
) -> Summary {
    session::collect(
        c,
        plan,
        out,
        Backend::Simulated { speed: None },
        options,
        stop,
        &mut |e| on(&e),
    )
    .unwrap()
}

fn phase_starts(r: &Recording) -> Vec<String> {
    r.events
        .iter()
        .filter(|(_, e)| e.kind == "phase_start")
        .map(|(_, e)| e.phase.clone())
        .collect()
}

#[test]
fn every_phase_is_recorded_and_present_waits_for_the_gate_on_all_arrays() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path(), 2, GATE, PURGE);
    let plan = campaign::plan(&c).unwrap();
    let out = dir.path().join("run");
    let stop = AtomicBool::new(false);
    let s = run(&c, &plan, &out, Options::default(), &stop, |_| {});
    assert_eq!(s.ended, Ended::Finished);
    assert_eq!(s.completed, ["d01-s01", "d01-s02"]);

    for t in &plan.trials {
        let r =
            Recording::read(&out.join("recordings").join(format!("{}.mcap", t.slot.id))).unwrap();
        // Purge and baseline (repeated while the gate times out and the purge is extended),
        // then the presentation.
        let phases = phase_starts(&r);
        let (gated, presented) = phases.split_at(phases.len() - 3);
        assert_eq!(presented, ["load", "present", "unload"], "{phases:?}");
        assert!(
            !gated.is_empty() && gated.chunks(2).all(|p| p == ["purge", "baseline"]),
            "{phases:?}"
        );
        let (reached, _) = *r
            .events
            .iter()
            .find(|(_, e)| e.kind == "baseline_reached")
            .unwrap();
        let (present, _) = *r
            .events
            .iter()
            .find(|(_, e)| e.kind == "phase_start" && e.phase == "present")
            .unwrap();
        assert!(reached <= present);
        // Recompute the gate from the recorded samples: over the last window before the pass,
        // every gas channel of every array is within the bounds.
        let rules = &c.baseline;
        for id in 0..6u8 {
            for ch in 0..7 {
                let w: Vec<(f64, f64)> = r
                    .samples
                    .iter()
                    .filter(|(t, m)| {
                        m.array_id == id
                            && *t <= reached
                            && reached.seconds_since(*t) <= rules.window_s
                    })
                    .map(|(t, m)| (t.seconds_since(reached), f64::from(m.gas[ch])))
                    .collect();
                assert!(w.len() as f64 >= rules.window_s * 10.0 - 2.0, "array {id}");
                let n = w.len() as f64;
                let mt = w.iter().map(|p| p.0).sum::<f64>() / n;
                let my = w.iter().map(|p| p.1).sum::<f64>() / n;
                let stt: f64 = w.iter().map(|p| (p.0 - mt).powi(2)).sum();
                let sty: f64 = w.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
                let sd = (w.iter().map(|p| (p.1 - my).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
                let b = if ch == 6 { &rules.hcho } else { &rules.mox };
                // f32 storage rounds the values a little: allow 1 %.
                assert!(
                    (sty / stt * 60.0).abs() <= b.slope_per_min * 1.01,
                    "array {id} channel {ch} slope"
                );
                assert!(sd <= b.std * 1.01, "array {id} channel {ch} std {sd}");
            }
        }
        // Ten samples a second on every array, over the whole trial.
        let seconds = r.samples.last().unwrap().0.seconds_since(r.samples[0].0);
        for id in 0..6u8 {
            let n = r.samples.iter().filter(|(_, m)| m.array_id == id).count() as f64;
            assert!((n / (seconds * 10.0) - 1.0).abs() < 0.01, "array {id}: {n}");
        }
        // The trial id names the campaign: unique across campaigns.
        assert_eq!(
            r.trial.as_ref().map(|t| t.trial_id.clone()),
            Some(format!("engine-test.{}", t.slot.id))
        );
        assert_eq!(r.attachments.len(), 3);
    }
    let (entries, _) = journal::read(&out.join("journal.jsonl")).unwrap();
    let states = journal::trial_states(&entries);
    assert!(
        states
            .values()
            .all(|s| s.state == Standing::Completed && s.attempts == 1)
    );
    let st = session::status(&out).unwrap();
    assert_eq!((st.completed, st.remaining, st.resume_at), (2, 0, None));
    let qc = st.trials[0].qc.as_ref().unwrap();
    assert!(qc.recovery_s.unwrap() >= 90.0 + 25.0);
    assert!(qc.arrays.iter().all(|a| a.gaps == 0 && a.out_of_range == 0));
}

#[test]
fn the_same_campaign_gives_byte_identical_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path(), 1, GATE, PURGE);
    let plan = campaign::plan(&c).unwrap();
    let stop = AtomicBool::new(false);
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    run(&c, &plan, &a, Options::default(), &stop, |_| {});
    run(&c, &plan, &b, Options::default(), &stop, |_| {});
    let file = |d: &Path| std::fs::read(d.join("recordings/d01-s01.mcap")).unwrap();
    assert_eq!(file(&a), file(&b));
    assert_eq!(
        std::fs::read(a.join("journal.jsonl")).unwrap(),
        std::fs::read(b.join("journal.jsonl")).unwrap()
    );
}

/// A gate no real air can pass: MOx std below a microvolt.
const IMPOSSIBLE: &str = "window_s = 10.0\nhold_s = 2.0\ntimeout_s = 30.0\nmox = { slope_per_min = 1.0, std = 1e-7, offset = 1.0 }";

#[test]
fn a_gate_that_never_passes_skips_when_told_to() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(
        dir.path(),
        2,
        &format!("{IMPOSSIBLE}\non_timeout = \"skip\""),
        "min_s = 20.0",
    );
    let plan = campaign::plan(&c).unwrap();
    let out = dir.path().join("run");
    let stop = AtomicBool::new(false);
    let s = run(&c, &plan, &out, Options::default(), &stop, |_| {});
    assert_eq!(s.ended, Ended::Finished);
    assert_eq!(s.skipped, ["d01-s01", "d01-s02"]);
    assert!(!out.join("recordings/d01-s01.mcap").exists());
    let r = Recording::read(&out.join("recordings/skipped/d01-s01.a1.mcap")).unwrap();
    assert_eq!(phase_starts(&r), ["purge", "baseline"]);
    assert!(
        r.events
            .iter()
            .any(|(_, e)| e.kind == "fault" && e.detail.contains("baseline_timeout"))
    );
}

#[test]
fn a_gate_that_never_passes_extends_the_purge_then_skips() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(
        dir.path(),
        1,
        &format!("{IMPOSSIBLE}\non_timeout = \"extend_purge\""),
        "min_s = 20.0\nextend_s = 15.0\nmax_s = 50.0",
    );
    let plan = campaign::plan(&c).unwrap();
    let out = dir.path().join("run");
    let stop = AtomicBool::new(false);
    let s = run(&c, &plan, &out, Options::default(), &stop, |_| {});
    assert_eq!(s.skipped, ["d01-s01"]);
    let r = Recording::read(&out.join("recordings/skipped/d01-s01.a1.mcap")).unwrap();
    // 20 s, then two 15 s extensions fit in 50 s; a third would not.
    assert_eq!(
        phase_starts(&r),
        [
            "purge", "baseline", "purge", "baseline", "purge", "baseline"
        ]
    );
    let on: Vec<bool> = r.fan.iter().map(|(_, on)| *on).collect();
    assert_eq!(on, [true, false, true, false, true, false]);
}

#[test]
fn a_gate_that_never_passes_aborts_when_told_to() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(
        dir.path(),
        2,
        &format!("{IMPOSSIBLE}\non_timeout = \"abort\""),
        "min_s = 20.0\nfan_after_abort = \"on\"",
    );
    let plan = campaign::plan(&c).unwrap();
    let out = dir.path().join("run");
    let stop = AtomicBool::new(false);
    let s = run(&c, &plan, &out, Options::default(), &stop, |_| {});
    assert_eq!(s.ended, Ended::Aborted);
    assert_eq!(s.remaining, 2);
    let r = Recording::read(&out.join("recordings/aborted/d01-s01.a1.mcap")).unwrap();
    assert_eq!(
        r.fan.last().map(|f| f.1),
        Some(true),
        "fan left in its safe state"
    );
    let (entries, _) = journal::read(&out.join("journal.jsonl")).unwrap();
    assert!(
        entries
            .iter()
            .any(|e| matches!(&e.record, Record::Aborted { trial, .. } if trial == "d01-s01"))
    );
    assert!(!entries.iter().any(|e| e.record.trial() == Some("d01-s02")));
}

#[test]
fn a_stop_parks_the_arm_and_a_resume_runs_the_trial_again() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path(), 2, GATE, PURGE);
    let plan = campaign::plan(&c).unwrap();
    let out = dir.path().join("run");
    let stop = AtomicBool::new(false);
    // Stop as the arm reaches the second trial's first waypoint.
    let s = run(&c, &plan, &out, Options::default(), &stop, |e| {
        if let SessionEvent::Engine(EngineEvent::Waypoint {
            trial, index: 0, ..
        }) = e
            && trial == "d01-s02"
        {
            stop.store(true, Ordering::SeqCst);
        }
    });
    assert_eq!(s.ended, Ended::Stopped);
    assert_eq!(s.completed, ["d01-s01"]);
    let stopped = Recording::read(&out.join("recordings/aborted/d01-s02.a1.mcap")).unwrap();
    let (_, last) = stopped.events.last().unwrap();
    assert_eq!(last.kind, "stop");
    let park = c.rig.park.joints.0;
    let q = &stopped.joints.last().unwrap().1;
    assert!(
        q.iter().zip(park).all(|(a, b)| (a - b).abs() < 0.02),
        "parked: {q:?}"
    );
    assert!(!out.join("recordings/d01-s02.mcap").exists());

    assert!(
        session::collect(
            &c,
            &plan,
            &out,
            Backend::Simulated { speed: None },
            Options::default(),
            &stop,
            &mut |_| {}
        )
        .is_err(),
        "a second run without --resume is refused"
    );
    stop.store(false, Ordering::SeqCst);
    let mut phases = Vec::new();
    let s = run(
        &c,
        &plan,
        &out,
        Options {
            resume: true,
            ..Options::default()
        },
        &stop,
        |e| {
            if let SessionEvent::Engine(EngineEvent::Phase { trial, phase }) = e {
                phases.push((trial.clone(), *phase));
            }
        },
    );
    assert_eq!(s.ended, Ended::Finished);
    assert_eq!(s.completed, ["d01-s02"]);
    assert!(phases.iter().all(|(t, _)| t == "d01-s02"));
    assert_eq!(phases.first().map(|p| p.1), Some(Phase::Purge));
    let (entries, _) = journal::read(&out.join("journal.jsonl")).unwrap();
    let completed: Vec<&str> = entries
        .iter()
        .filter_map(|e| match &e.record {
            Record::Completed { trial, .. } => Some(trial.as_str()),
            _ => None,
        })
        .collect();
    assert_eq!(completed, ["d01-s01", "d01-s02"]);
    let states = journal::trial_states(&entries);
    assert_eq!(states["d01-s02"].attempts, 2);
    // The journal's hash is the file's.
    let hash = session::layout::file_hash(&out.join("recordings/d01-s02.mcap")).unwrap();
    assert_eq!(states["d01-s02"].blake3.as_deref(), Some(hash.as_str()));
}

/// A simulated array link that goes away for 2 s after `after` polls and then comes back,
/// the way `SerialArrayLink` reports a Bluetooth drop.
struct Flaky {
    inner: Box<dyn scensory_rig::ArrayLink>,
    polls: u32,
    after: u32,
    events: Vec<scensory_rig::LinkEvent>,
    clock: scensory_rig::clock::SimClock,
}

impl scensory_rig::ArrayLink for Flaky {
    fn array_id(&self) -> u8 {
        self.inner.array_id()
    }

    fn poll(&mut self) -> Result<Vec<scensory_rig::Sample>, scensory_rig::RigError> {
        use scensory_rig::LinkEvent;
        use scensory_rig::clock::Clock;
        self.polls += 1;
        let samples = self.inner.poll()?;
        let now = self.clock.now();
        if self.polls == self.after {
            self.events.push(LinkEvent::Disconnected {
                at: now,
                reason: "rfcomm0: read error: Broken pipe".into(),
            });
        }
        if self.polls == self.after + 20 {
            self.events.push(LinkEvent::Reconnected {
                at: now,
                down_s: 2.0,
            });
        }
        // Lost while away.
        let away = (self.after..self.after + 20).contains(&self.polls);
        Ok(if away { Vec::new() } else { samples })
    }

    fn take_events(&mut self) -> Vec<scensory_rig::LinkEvent> {
        std::mem::take(&mut self.events)
    }
}

/// Runs one trial of `c` with array 2's link dropping for 2 s during the purge.
fn run_with_a_dropped_link(c: &Campaign, out: &Path) -> (CampaignPlan, Summary) {
    use scensory_rig::ArrayLink;
    use scensory_rig::Devices;
    use scensory_rig::clock::SimClock;
    use scensory_sim::SimRig;
    let plan = campaign::plan(c).unwrap();
    let clock = SimClock::new(plan.days[0].start);
    let sim = SimRig::new(&c.rig, c.sim.clone(), c.seed, clock.clone()).unwrap();
    let mut arrays: Vec<Box<dyn ArrayLink>> = Vec::new();
    for l in sim.arrays().unwrap() {
        if l.array_id() == 2 {
            arrays.push(Box::new(Flaky {
                inner: Box::new(l),
                polls: 0,
                // Well into the purge, before the gate is evaluated.
                after: 300,
                events: Vec::new(),
                clock: clock.clone(),
            }));
        } else {
            arrays.push(Box::new(l));
        }
    }
    let mut devices = Devices {
        arm: Box::new(sim.arm()),
        arrays,
        fan: Box::new(sim.fan()),
        operator: Box::new(sim.operator()),
    };
    devices.arm.set_torque(true).unwrap();
    let stop = AtomicBool::new(false);
    let summary = session::collect(
        c,
        &plan,
        out,
        Backend::Devices {
            devices,
            clock: &clock,
        },
        Options::default(),
        &stop,
        &mut |_| {},
    )
    .unwrap();
    (plan, summary)
}

#[test]
fn a_dropped_link_is_recorded_with_the_gap_it_left() {
    let dir = tempfile::tempdir().unwrap();
    let c = campaign(dir.path(), 1, GATE, PURGE);
    let out = dir.path().join("run");
    let (plan, summary) = run_with_a_dropped_link(&c, &out);
    assert_eq!(summary.completed.len(), 1, "{summary:?}");
    let file = out
        .join("recordings")
        .join(format!("{}.mcap", plan.trials[0].slot.id));
    let rec = Recording::read(&file).unwrap();
    let kinds: Vec<(&str, String)> = rec
        .events
        .iter()
        .filter(|(_, e)| e.kind.starts_with("link_") || e.kind == "gap")
        .map(|(_, e)| (e.kind.as_str(), e.detail.clone()))
        .collect();
    assert_eq!(kinds.len(), 3, "{kinds:?}");
    assert_eq!(kinds[0].0, "link_down");
    assert!(kinds[0].1.contains("\"array\":2") && kinds[0].1.contains("Broken pipe"));
    // The gap shows in the sequence numbers when samples come again, then the return.
    assert_eq!(kinds[1].0, "gap");
    assert!(
        kinds[1].1.contains("\"array\":2") && kinds[1].1.contains("\"lost\":20"),
        "{kinds:?}"
    );
    assert_eq!(kinds[2].0, "link_up");
    assert!(kinds[2].1.contains("\"down_s\":2.0"), "{kinds:?}");
    // And `campaign status` shows it in the trial's QC.
    let status = session::status(&out).unwrap();
    let qc = status.trials[0].qc.as_ref().unwrap();
    let a2 = qc.arrays.iter().find(|a| a.id == 2).unwrap();
    assert_eq!((a2.gaps, a2.missing), (1, 20), "{a2:?}");
    assert!(qc.arrays.iter().filter(|a| a.id != 2).all(|a| a.gaps == 0));
}

#[test]
fn the_gap_policy_stops_a_trial_whose_link_stays_down_too_long() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = campaign(dir.path(), 1, GATE, PURGE);
    // The link is away 2 s; the policy allows 1.
    c.trial.max_link_loss_s = Some(1.0);
    let out = dir.path().join("run");
    let (plan, summary) = run_with_a_dropped_link(&c, &out);
    assert_eq!(summary.ended, Ended::Stopped, "{summary:?}");
    assert!(summary.completed.is_empty());
    let reason = summary.reason.as_deref().unwrap_or_default();
    assert!(
        reason.contains("array 2's link has been down for 1.")
            && reason.contains("trial.max_link_loss_s (1 s)"),
        "{reason}"
    );
    // The trial is left to run again on resume, its partial recording kept aside.
    let status = session::status(&out).unwrap();
    assert_eq!(status.trials[0].id, plan.trials[0].slot.id);
    assert_ne!(
        status.trials[0].state,
        Standing::Completed,
        "{:?}",
        status.trials[0]
    );

    // A policy that is not a positive number is named.
    let text = std::fs::read_to_string(dir.path().join("campaign.toml"))
        .unwrap()
        .replace("seed = 3\n", "seed = 3\nmax_link_loss_s = -1.0\n");
    let e = Campaign::from_toml(&text, &dir.path().join("campaign.toml")).unwrap_err();
    assert!(
        e.to_string()
            .contains("trial.max_link_loss_s: must be a positive number, got -1"),
        "{e}"
    );
}
