//! The run engine: one trial's phases (DESIGN section 5) — `purge`, `baseline`, `load`,
//! `present`, `unload` — over the rig traits and an injected clock, recorded as it goes.
//!
//! The engine ticks at the arrays' 10 Hz: every tick drains the array links, reads the arm,
//! records samples, joint states and the dish pose from forward kinematics, feeds the baseline
//! gate and QC, and checks the stop flag. Every phase boundary, waypoint, operator action, gap,
//! link drop and return, and fault is a `TrialEvent` in the recording. A stop (Ctrl-C) or a device fault halts motion, parks
//! the arm along a clear route and leaves the fan in its safe state. Progress goes to a callback;
//! the engine never prints. Files and the journal are the session's business
//! ([`crate::session`]).

pub mod gate;

use crate::campaign::{Campaign, GateRules, OnTimeout, PlannedTrial, PurgeMode, PurgeRules};
use crate::{CollectorError, Result};
use gate::{DayReferences, Gate, GateStatus, Reference};
use scensory_arm::{JOINT_NAMES, Joints, Move, Planner};
pub use scensory_dataset::recording::Phase;
use scensory_dataset::recording::{EventKind, Recorder, msg};
use scensory_labeling::Timestamp;
use scensory_rig::{ArmState, Clock, Devices, LinkCounters, LinkEvent, LoadRequest, Qc, RigError};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};

/// The arrays' sample period, and the engine's tick (ns).
const TICK_NS: u64 = 100_000_000;
/// How long past its planned duration a move may take before it is a fault (s).
const MOVE_GRACE_S: f64 = 5.0;
/// How far from its target an arrived arm may be (rad).
const ARRIVAL_TOLERANCE_RAD: f64 = 0.02;

/// What the engine reports while it runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EngineEvent {
    /// A phase began.
    Phase {
        /// Trial id.
        trial: String,
        /// The phase.
        phase: Phase,
    },
    /// Once per second: where the trial is.
    Tick {
        /// Trial id.
        trial: String,
        /// The phase.
        phase: Phase,
        /// Seconds in the phase.
        phase_s: f64,
        /// The time (ns since the epoch).
        now_ns: u64,
    },
    /// The baseline gate was evaluated.
    Gate {
        /// Trial id.
        trial: String,
        /// Where every array stands.
        status: GateStatus,
    },
    /// The arm reached waypoint `index` of `of`.
    Waypoint {
        /// Trial id.
        trial: String,
        /// Waypoint index.
        index: usize,
        /// Waypoints in the trial.
        of: usize,
    },
    /// The operator is asked to act.
    Operator {
        /// Trial id.
        trial: String,
        /// What they are asked.
        prompt: String,
    },
    /// Something went wrong that the trial handles (a timeout, a gap) or cannot (a fault).
    Warning {
        /// Trial id.
        trial: String,
        /// What happened.
        message: String,
    },
}

/// How a trial ended.
#[derive(Debug, Clone, PartialEq)]
pub enum TrialOutcome {
    /// Every phase ran; the recording is whole.
    Completed {
        /// Its QC.
        qc: Qc,
        /// The gate's window means as it passed: the next trial's reference under
        /// [`crate::campaign::ReferencePolicy::LastPass`], and the day's when it was the day's
        /// first pass.
        reference: Option<Reference>,
    },
    /// The gate never passed and the policy said skip (or purge extensions ran out).
    Skipped {
        /// Why.
        reason: String,
        /// QC of what was recorded.
        qc: Qc,
    },
    /// The gate never passed and the policy said abort: the campaign stops.
    Aborted {
        /// Why.
        reason: String,
    },
    /// Stopped by the user or by a device fault; the trial must be run again.
    Stopped {
        /// Why.
        reason: String,
        /// Whether the sample is still on the arm (the operator must remove it).
        sample_mounted: bool,
    },
}

/// Why a phase did not run to its end.
enum Halt {
    /// The stop flag was raised.
    Stop,
    /// A device failed or refused.
    Fault(String),
    /// Recording failed (disk full, ...): nothing more can be kept.
    Error(CollectorError),
}

impl From<CollectorError> for Halt {
    fn from(e: CollectorError) -> Self {
        Halt::Error(e)
    }
}

impl From<RigError> for Halt {
    fn from(e: RigError) -> Self {
        Halt::Fault(e.to_string())
    }
}

impl From<scensory_dataset::DatasetError> for Halt {
    fn from(e: scensory_dataset::DatasetError) -> Self {
        Halt::Error(e.into())
    }
}

type Step<T = ()> = std::result::Result<T, Halt>;

/// How long a trial purges before its first gate, and what that came from.
#[derive(Debug, Clone, PartialEq)]
pub struct PurgeChoice {
    /// Seconds.
    pub seconds: f64,
    /// Under [`PurgeMode::Adaptive`], the day's recovery times it was chosen from (none for a
    /// fixed purge).
    pub day_recoveries_s: Option<Vec<f64>>,
}

impl PurgeChoice {
    /// A purge of `seconds`, as fixed.
    pub fn fixed(seconds: f64) -> Self {
        Self {
            seconds,
            day_recoveries_s: None,
        }
    }

    /// The first purge of a trial under `purge` and `gate`, after the day's trials so far
    /// recovered in `day_recoveries_s` (from the end of an exposure to the gate's pass):
    /// `purge.min_s` when fixed; when adaptive, their median less the gate's window and hold
    /// (a recovery spends at least those at the gate, and the rest the fan could have spent
    /// clearing the box), within `purge.min_s` and `purge.max_s`, and `purge.min_s` for a
    /// day's first trial.
    pub fn for_trial(purge: &PurgeRules, gate: &GateRules, day_recoveries_s: &[f64]) -> Self {
        match purge.mode {
            PurgeMode::Fixed => Self::fixed(purge.min_s),
            PurgeMode::Adaptive => {
                let mut sorted: Vec<f64> = day_recoveries_s
                    .iter()
                    .copied()
                    .filter(|r| r.is_finite())
                    .collect();
                sorted.sort_by(f64::total_cmp);
                let mid = sorted.len() / 2;
                let median = if sorted.len() % 2 == 1 {
                    sorted.get(mid).copied()
                } else {
                    // Of an even count (none: no median), the mean of the middle two.
                    let lower = mid.checked_sub(1).and_then(|i| sorted.get(i));
                    lower.zip(sorted.get(mid)).map(|(a, b)| (a + b) / 2.0)
                };
                let seconds = median.map_or(purge.min_s, |m| {
                    (m - gate.window_s - gate.hold_s).clamp(purge.min_s, purge.max_s)
                });
                Self {
                    seconds,
                    day_recoveries_s: Some(day_recoveries_s.to_vec()),
                }
            }
        }
    }
}

/// Time a trial has spent getting back to baseline.
struct Spent {
    /// The start of its first purge (the end of the previous exposure).
    since: Timestamp,
    /// Purging, extensions included (s).
    purge_s: f64,
    /// Waiting at the gate (s).
    baseline_s: f64,
}

/// What a baseline timeout leads to.
enum AfterTimeout {
    /// Purge again for this long (s), then gate again.
    Purge(f64),
    /// The trial ends here.
    End(TrialOutcome),
}

/// One running trial's state.
struct TrialRun<'r> {
    rec: &'r mut Recorder,
    id: String,
    qc: Qc,
    gate: Option<Gate>,
    next_tick: Timestamp,
    next_report: Timestamp,
    phase: Phase,
    phase_start: Timestamp,
    arm: Option<ArmState>,
    mounted: bool,
    /// While parking after a stop, the stop flag no longer interrupts.
    stoppable: bool,
    /// Arrays whose link is down, since when.
    links_down: Vec<(u8, Timestamp)>,
}

/// The run engine over one rig.
pub struct Engine<'a> {
    devices: &'a mut Devices,
    clock: &'a dyn Clock,
    planner: Planner,
    campaign: &'a Campaign,
    ids: Vec<u8>,
    stop: &'a AtomicBool,
    report: &'a mut dyn FnMut(EngineEvent),
}

impl std::fmt::Debug for Engine<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("campaign", &self.campaign.name)
            .finish_non_exhaustive()
    }
}

fn event(
    stamp: Timestamp,
    trial: &str,
    kind: EventKind,
    phase: Phase,
    waypoint: Option<usize>,
    detail: serde_json::Value,
) -> msg::TrialEvent {
    msg::TrialEvent::new(stamp, trial, kind, phase, waypoint, &detail)
}

impl<'a> Engine<'a> {
    /// An engine for `campaign`'s rig driving `devices` on `clock`; `stop` is polled every tick
    /// and `report` hears the progress.
    pub fn new(
        campaign: &'a Campaign,
        devices: &'a mut Devices,
        clock: &'a dyn Clock,
        stop: &'a AtomicBool,
        report: &'a mut dyn FnMut(EngineEvent),
    ) -> Result<Self> {
        let planner = Planner::new(&campaign.rig)?;
        let ids = devices.arrays.iter().map(|a| a.array_id()).collect();
        Ok(Self {
            devices,
            clock,
            planner,
            campaign,
            ids,
            stop,
            report,
        })
    }

    /// The arrays' ids, in rig order.
    pub fn array_ids(&self) -> &[u8] {
        &self.ids
    }

    /// Runs `trial` into `rec`, purging `purge` before the first gate and gating on
    /// `references` (the day's clean air, if already known). Device faults and stops end in
    /// [`TrialOutcome::Stopped`] after the arm is parked; only a failure to record is an `Err`.
    pub fn run_trial(
        &mut self,
        trial: &PlannedTrial,
        rec: &mut Recorder,
        references: Option<&DayReferences>,
        purge: &PurgeChoice,
    ) -> Result<TrialOutcome> {
        let now = self.clock.now();
        let mut run = TrialRun {
            rec,
            id: trial.slot.id.clone(),
            qc: Qc::new(&self.ids),
            gate: None,
            next_tick: now.plus_ns(TICK_NS),
            next_report: now,
            phase: Phase::Purge,
            phase_start: now,
            arm: None,
            mounted: false,
            stoppable: true,
            links_down: Vec::new(),
        };
        let start = now;
        let counted: Vec<LinkCounters> = self.devices.arrays.iter().map(|l| l.counters()).collect();
        let result = self.phases(&mut run, trial, references, purge);
        let outcome = match result {
            Ok(outcome) => outcome,
            Err(Halt::Stop) => {
                self.safe_stop(&mut run, "stopped by the user")?;
                TrialOutcome::Stopped {
                    reason: "stopped by the user".into(),
                    sample_mounted: run.mounted,
                }
            }
            Err(Halt::Fault(f)) => {
                let reason = format!("device fault: {f}");
                self.safe_stop(&mut run, &reason)?;
                TrialOutcome::Stopped {
                    reason,
                    sample_mounted: run.mounted,
                }
            }
            Err(Halt::Error(e)) => {
                // Recording failed: still make the rig safe, then report the failure.
                let _ = self.safe_stop(&mut run, &e.to_string());
                return Err(e);
            }
        };
        run.qc.finish(start, self.clock.now());
        for (link, before) in self.devices.arrays.iter().zip(&counted) {
            let now = link.counters();
            run.qc.bad_lines(
                link.array_id(),
                (now.garbage + now.bad_checksum + now.non_finite + now.wrong_id).saturating_sub(
                    before.garbage + before.bad_checksum + before.non_finite + before.wrong_id,
                ),
            );
        }
        Ok(match outcome {
            TrialOutcome::Completed { reference, .. } => TrialOutcome::Completed {
                qc: run.qc,
                reference,
            },
            TrialOutcome::Skipped { reason, .. } => TrialOutcome::Skipped { reason, qc: run.qc },
            other => other,
        })
    }

    /// The trial's phases in order; a baseline gate that never passes ends it early, skipped or
    /// aborted by the campaign's policy.
    fn phases(
        &mut self,
        run: &mut TrialRun<'_>,
        trial: &PlannedTrial,
        references: Option<&DayReferences>,
        purge: &PurgeChoice,
    ) -> Step<TrialOutcome> {
        let new_reference = match self.purge_until_baseline(run, references, purge)? {
            Ok(new_reference) => new_reference,
            Err(gave_up) => return Ok(gave_up),
        };
        self.load(run, trial)?;
        self.present(run, trial)?;
        self.unload(run, trial)?;
        Ok(TrialOutcome::Completed {
            qc: Qc::default(),
            reference: new_reference,
        })
    }

    /// `purge` (first as `first` says) then `baseline`, again with a purge extension while the
    /// policy allows, until the gate passes: the gate's means as it passed (`Ok`), or the
    /// outcome of a gate that never passed (`Err`: skipped or aborted).
    fn purge_until_baseline(
        &mut self,
        run: &mut TrialRun<'_>,
        references: Option<&DayReferences>,
        first: &PurgeChoice,
    ) -> Step<Result<Option<Reference>, TrialOutcome>> {
        let mut spent = Spent {
            since: self.clock.now(),
            purge_s: 0.0,
            baseline_s: 0.0,
        };
        let mut purge = first.clone();
        loop {
            self.purge(run, &purge)?;
            spent.purge_s += purge.seconds;
            let (passed, gate) = self.baseline(run, references, &mut spent)?;
            if passed {
                return self.baseline_reached(run, gate, references, &spent).map(Ok);
            }
            match self.gate_timed_out(run, gate, spent.purge_s)? {
                AfterTimeout::Purge(seconds) => purge = PurgeChoice::fixed(seconds),
                AfterTimeout::End(outcome) => return Ok(Err(outcome)),
            }
        }
    }

    /// `purge`: the fan on for `choice.seconds` (the event says how they were chosen).
    fn purge(&mut self, run: &mut TrialRun<'_>, choice: &PurgeChoice) -> Step {
        let detail = match &choice.day_recoveries_s {
            None => serde_json::json!({ "seconds": choice.seconds }),
            Some(r) => serde_json::json!({
                "seconds": choice.seconds,
                "adaptive": { "day_recoveries_s": r },
            }),
        };
        self.begin(run, Phase::Purge, detail)?;
        self.set_fan(run, true)?;
        self.wait_s(run, choice.seconds)?;
        self.end(run)
    }

    /// `baseline`: the fan off, ticking until the gate passes or times out; whether it passed
    /// and the gate as it ended (its phase is still open).
    fn baseline(
        &mut self,
        run: &mut TrialRun<'_>,
        references: Option<&DayReferences>,
        spent: &mut Spent,
    ) -> Step<(bool, Option<Gate>)> {
        let rules = &self.campaign.baseline;
        self.set_fan(run, false)?;
        self.begin(run, Phase::Baseline, serde_json::json!({}))?;
        let start = self.clock.now();
        run.gate = Some(Gate::new(rules.clone(), &self.ids, references.cloned()));
        let passed = self.await_gate(run, rules.timeout_s)?;
        spent.baseline_s += self.clock.now().seconds_since(start);
        Ok((passed, run.gate.take()))
    }

    /// Records the pass (recovery time, the gate's means, and how far they lie from the day's
    /// first reference) and ends `baseline`; the gate's means.
    fn baseline_reached(
        &mut self,
        run: &mut TrialRun<'_>,
        gate: Option<Gate>,
        references: Option<&DayReferences>,
        spent: &Spent,
    ) -> Step<Option<Reference>> {
        let recovery_s = self.clock.now().seconds_since(spent.since);
        run.qc.recovery_s = Some(recovery_s);
        run.qc.baseline_s = Some(spent.baseline_s);
        let means = gate.map(|g| g.means());
        let rules = &self.campaign.baseline;
        let drift = match (references, &means) {
            (Some(r), Some(m)) => DayReferences {
                first: r.first.clone(),
                last: m.clone(),
            }
            .drift(rules),
            _ => 0.0,
        };
        run.qc.purge_s = Some(spent.purge_s);
        run.qc.day_drift = Some(drift);
        self.record(
            run,
            EventKind::BaselineReached,
            None,
            serde_json::json!({
                "recovery_s": recovery_s,
                "baseline_s": spent.baseline_s,
                "purge_s": spent.purge_s,
                "sets_day_reference": references.is_none(),
                "reference": rules.reference,
                "window_s": rules.window_s,
                "hold_s": rules.hold_s,
                "day_drift_offset_bounds": drift,
                "means": means.as_ref().map(|m| &m.means),
            }),
        )?;
        self.end(run)?;
        Ok(means)
    }

    /// A gate that did not pass in time: records the fault and ends `baseline`, then does what
    /// the policy says (after `purged_s` of purging so far): purge again for an extension, skip
    /// the trial, or abort the campaign.
    fn gate_timed_out(
        &mut self,
        run: &mut TrialRun<'_>,
        gate: Option<Gate>,
        purged_s: f64,
    ) -> Step<AfterTimeout> {
        let rules = &self.campaign.baseline;
        let purge = &self.campaign.purge;
        let worst = gate
            .map(|g| {
                g.status()
                    .arrays
                    .iter()
                    .filter(|a| !a.pass)
                    .map(|a| {
                        format!(
                            "array {} {} {} x{:.1}",
                            a.id,
                            a.worst_channel,
                            a.worst_statistic.as_str(),
                            a.worst_ratio
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default();
        let extend =
            rules.on_timeout == OnTimeout::ExtendPurge && purged_s + purge.extend_s <= purge.max_s;
        let action = match (rules.on_timeout, extend) {
            (OnTimeout::ExtendPurge, true) => OnTimeout::ExtendPurge,
            (OnTimeout::Abort, _) => OnTimeout::Abort,
            _ => OnTimeout::Skip,
        };
        let why = if worst.is_empty() {
            format!(
                "every array within bounds, but not yet for {:.0} s",
                rules.hold_s
            )
        } else {
            worst.clone()
        };
        let reason = format!(
            "baseline not reached in {:.0} s ({why}); {action}",
            rules.timeout_s
        );
        let (extend_s, fan_after_abort) = (purge.extend_s, purge.fan_after_abort);
        self.record(
            run,
            EventKind::Fault,
            None,
            serde_json::json!({ "reason": "baseline_timeout", "action": action, "arrays": worst }),
        )?;
        self.end(run)?;
        (self.report)(EngineEvent::Warning {
            trial: run.id.clone(),
            message: reason.clone(),
        });
        Ok(match action {
            OnTimeout::ExtendPurge => AfterTimeout::Purge(extend_s),
            OnTimeout::Abort => {
                self.set_fan(run, fan_after_abort)?;
                AfterTimeout::End(TrialOutcome::Aborted { reason })
            }
            OnTimeout::Skip => AfterTimeout::End(TrialOutcome::Skipped {
                reason,
                qc: Qc::default(),
            }),
        })
    }

    /// `load`: the operator is asked to mount the sample, and does.
    fn load(&mut self, run: &mut TrialRun<'_>, trial: &PlannedTrial) -> Step {
        let slot = &trial.slot;
        self.begin(
            run,
            Phase::Load,
            serde_json::json!({ "sample": slot.sample }),
        )?;
        let prompt = self.campaign.operator.load_text(slot);
        self.ask(run, "load", &prompt)?;
        self.devices.operator.load(&LoadRequest {
            trial_id: slot.id.clone(),
            species: slot.species.clone(),
            sample_id: slot.sample.clone(),
            culture_age_days: slot.culture_age_days,
        })?;
        run.mounted = true;
        self.end(run)
    }

    /// `present`: the routed legs to each waypoint, and the seeded dwell there.
    fn present(&mut self, run: &mut TrialRun<'_>, trial: &PlannedTrial) -> Step {
        let of = trial.plan.waypoints.len();
        self.begin(run, Phase::Present, serde_json::json!({ "waypoints": of }))?;
        for (i, wp) in trial.plan.waypoints.iter().enumerate() {
            let legs = trial.plan.legs.get(i).map(Vec::as_slice).unwrap_or(&[]);
            self.move_along(run, legs)?;
            let dwell = trial.dwell_s.get(i).copied().unwrap_or(0.0);
            self.record(
                run,
                EventKind::WaypointArrive,
                Some(i),
                serde_json::json!({ "p_in_bed_m": wp.p_in_bed_m, "dwell_s": dwell }),
            )?;
            (self.report)(EngineEvent::Waypoint {
                trial: run.id.clone(),
                index: i,
                of,
            });
            self.wait_s(run, dwell)?;
            self.record(
                run,
                EventKind::WaypointLeave,
                Some(i),
                serde_json::json!({}),
            )?;
        }
        self.end(run)
    }

    /// `unload`: the leg back to park, and the operator removes the sample.
    fn unload(&mut self, run: &mut TrialRun<'_>, trial: &PlannedTrial) -> Step {
        self.begin(run, Phase::Unload, serde_json::json!({}))?;
        let of = trial.plan.waypoints.len();
        let back = trial.plan.legs.get(of).map(Vec::as_slice).unwrap_or(&[]);
        self.move_along(run, back)?;
        let prompt = self.campaign.operator.unload_text(&trial.slot);
        self.ask(run, "unload", &prompt)?;
        self.devices.operator.unload()?;
        run.mounted = false;
        self.end(run)
    }

    /// One tick: wait for it, drain every link, read the arm, record, feed the gate and QC.
    fn tick(&mut self, run: &mut TrialRun<'_>) -> Step {
        self.clock.sleep_until(run.next_tick);
        run.next_tick = run.next_tick.plus_ns(TICK_NS);
        for link in &mut self.devices.arrays {
            for s in link.poll()? {
                if let Some(lost) = run.qc.sample(s.array_id, s.seq, &s.values) {
                    let e = event(
                        s.stamp,
                        &run.id,
                        EventKind::Gap,
                        run.phase,
                        None,
                        serde_json::json!({ "array": s.array_id, "lost": lost, "seq": s.seq }),
                    );
                    run.rec.event(s.stamp, &e)?;
                }
                run.rec
                    .array_sample(s.stamp, s.array_id, s.seq, &s.values)?;
                if let Some(g) = run.gate.as_mut() {
                    g.push(s.array_id, s.stamp, &s.values);
                }
            }
            // A dropped link (Bluetooth) and its return, as the link saw them.
            let array = link.array_id();
            for e in link.take_events() {
                let (at, kind, detail) = match e {
                    LinkEvent::Disconnected { at, reason } => {
                        run.links_down.retain(|(id, _)| *id != array);
                        run.links_down.push((array, at));
                        (
                            at,
                            EventKind::LinkDown,
                            serde_json::json!({ "array": array, "reason": reason }),
                        )
                    }
                    LinkEvent::Reconnected { at, down_s } => {
                        run.links_down.retain(|(id, _)| *id != array);
                        (
                            at,
                            EventKind::LinkUp,
                            serde_json::json!({ "array": array, "down_s": down_s }),
                        )
                    }
                };
                run.rec
                    .event(at, &event(at, &run.id, kind, run.phase, None, detail))?;
            }
        }
        self.apply_gap_policy(run)?;
        let state = self.devices.arm.state()?;
        run.rec.joint_state(
            state.stamp,
            &JOINT_NAMES,
            &state.positions.0,
            &state.velocities,
        )?;
        let p = self
            .planner
            .dish_at(&state.positions)
            .map_err(CollectorError::from)?;
        run.rec.source_pose(state.stamp, p)?;
        run.arm = Some(state);
        let now = self.clock.now();
        if let Some(g) = run.gate.as_mut()
            && let Some(status) = g.evaluate(now)
        {
            (self.report)(EngineEvent::Gate {
                trial: run.id.clone(),
                status: status.clone(),
            });
        }
        if now >= run.next_report {
            run.next_report = run.next_report.plus_ns(Timestamp::SECOND_NS);
            (self.report)(EngineEvent::Tick {
                trial: run.id.clone(),
                phase: run.phase,
                phase_s: now.seconds_since(run.phase_start),
                now_ns: now.as_ns(),
            });
        }
        if run.stoppable && self.stop.load(Ordering::Relaxed) {
            return Err(Halt::Stop);
        }
        Ok(())
    }

    fn wait_s(&mut self, run: &mut TrialRun<'_>, seconds: f64) -> Step {
        let end = self.clock.now().plus_s(seconds);
        while self.clock.now() < end {
            self.tick(run)?;
        }
        Ok(())
    }

    /// Ticks until the gate passes (`true`) or `timeout_s` runs out (`false`).
    fn await_gate(&mut self, run: &mut TrialRun<'_>, timeout_s: f64) -> Step<bool> {
        let end = self.clock.now().plus_s(timeout_s);
        while self.clock.now() < end {
            self.tick(run)?;
            if run.gate.as_ref().is_some_and(|g| g.status().passed) {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Runs `moves` one after another, each watched until the arm is at its target.
    fn move_along(&mut self, run: &mut TrialRun<'_>, moves: &[Move]) -> Step {
        for mv in moves {
            self.devices.arm.move_to(mv.to, mv.duration_s, mv.accel_s)?;
            let start = self.clock.now();
            let deadline = start.plus_s(mv.duration_s + MOVE_GRACE_S);
            loop {
                self.tick(run)?;
                let now = self.clock.now();
                let arrived = now.seconds_since(start) >= mv.duration_s
                    && run.arm.as_ref().is_some_and(|s| {
                        !s.moving && s.positions.max_abs_diff(&mv.to) <= ARRIVAL_TOLERANCE_RAD
                    });
                if arrived {
                    break;
                }
                if now >= deadline {
                    return Err(Halt::Fault(format!(
                        "the arm did not reach its target within {:.1} s of the move's {:.1} s",
                        MOVE_GRACE_S, mv.duration_s
                    )));
                }
            }
        }
        Ok(())
    }

    fn set_fan(&mut self, run: &mut TrialRun<'_>, on: bool) -> Step {
        self.devices.fan.set(on)?;
        run.rec.fan(self.clock.now(), on)?;
        Ok(())
    }

    fn record(
        &mut self,
        run: &mut TrialRun<'_>,
        kind: EventKind,
        waypoint: Option<usize>,
        detail: serde_json::Value,
    ) -> Step {
        let now = self.clock.now();
        run.rec
            .event(now, &event(now, &run.id, kind, run.phase, waypoint, detail))?;
        Ok(())
    }

    fn begin(&mut self, run: &mut TrialRun<'_>, phase: Phase, detail: serde_json::Value) -> Step {
        run.phase = phase;
        run.phase_start = self.clock.now();
        self.record(run, EventKind::PhaseStart, None, detail)?;
        (self.report)(EngineEvent::Phase {
            trial: run.id.clone(),
            phase,
        });
        Ok(())
    }

    fn end(&mut self, run: &mut TrialRun<'_>) -> Step {
        let seconds = self.clock.now().seconds_since(run.phase_start);
        // Purge and baseline are timed where the gate loop extends them.
        let spent = match run.phase {
            Phase::Load => Some(&mut run.qc.load_s),
            Phase::Present => Some(&mut run.qc.present_s),
            Phase::Unload => Some(&mut run.qc.unload_s),
            Phase::Purge | Phase::Baseline => None,
        };
        if let Some(total) = spent {
            *total = Some(total.unwrap_or(0.0) + seconds);
        }
        self.record(
            run,
            EventKind::PhaseEnd,
            None,
            serde_json::json!({ "seconds": seconds }),
        )
    }

    /// The trial's gap policy (`trial.max_link_loss_s`): a link down too long stops the trial.
    fn apply_gap_policy(&mut self, run: &TrialRun<'_>) -> Step {
        let Some(max_s) = self.campaign.trial.max_link_loss_s else {
            return Ok(());
        };
        if !run.stoppable {
            return Ok(());
        }
        let now = self.clock.now();
        match run
            .links_down
            .iter()
            .find(|(_, since)| now.seconds_since(*since) > max_s)
        {
            Some((array, since)) => Err(Halt::Fault(format!(
                "array {array}'s link has been down for {:.1} s, longer than \
                 trial.max_link_loss_s ({max_s} s)",
                now.seconds_since(*since)
            ))),
            None => Ok(()),
        }
    }

    fn ask(&mut self, run: &mut TrialRun<'_>, action: &str, prompt: &str) -> Step {
        self.record(
            run,
            EventKind::Operator,
            None,
            serde_json::json!({ "action": action, "prompt": prompt }),
        )?;
        (self.report)(EngineEvent::Operator {
            trial: run.id.clone(),
            prompt: prompt.to_string(),
        });
        Ok(())
    }

    /// Holds the arm where it is, parks it along a clear route, puts the fan in its safe state
    /// and records the stop. Problems on the way are recorded and reported, not raised: the
    /// recording must still be finished.
    fn safe_stop(&mut self, run: &mut TrialRun<'_>, reason: &str) -> Result<()> {
        run.stoppable = false;
        let mut problems = Vec::new();
        let here = match self.devices.arm.state() {
            Ok(s) => Some(s.positions),
            Err(e) => {
                problems.push(format!("arm state: {e}"));
                None
            }
        };
        if let Some(here) = here {
            // A zero-length move to where it is stops the profile at once.
            if let Err(e) = self.devices.arm.move_to(here, 0.0, 0.0) {
                problems.push(format!("halt: {e}"));
            }
            match self.park_route(here) {
                Ok(moves) => {
                    if let Err(h) = self.move_along(run, &moves) {
                        problems.push(match h {
                            Halt::Fault(f) => format!("park: {f}"),
                            Halt::Error(e) => return Err(e),
                            Halt::Stop => "park interrupted".into(),
                        });
                    }
                }
                Err(e) => problems.push(format!("no clear route to park; the arm holds: {e}")),
            }
        }
        let fan_on = self.campaign.purge.fan_after_abort;
        if let Err(e) = self.devices.fan.set(fan_on) {
            problems.push(format!("fan: {e}"));
        } else {
            run.rec.fan(self.clock.now(), fan_on)?;
        }
        for p in &problems {
            (self.report)(EngineEvent::Warning {
                trial: run.id.clone(),
                message: p.clone(),
            });
        }
        let now = self.clock.now();
        let detail = serde_json::json!({
            "reason": reason,
            "sample_mounted": run.mounted,
            "fan_on": fan_on,
            "problems": problems,
        });
        run.rec.event(
            now,
            &event(now, &run.id, EventKind::Stop, run.phase, None, detail),
        )?;
        Ok(())
    }

    fn park_route(&mut self, here: Joints) -> std::result::Result<Vec<Move>, String> {
        let park = self.planner.park();
        if here.max_abs_diff(&park) < 1e-6 {
            return Ok(Vec::new());
        }
        self.planner.route(here, park).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::{Bounds, ReferencePolicy};

    #[test]
    fn the_adaptive_purge_takes_the_days_median_recovery_less_the_gate() {
        let mut purge = PurgeRules {
            min_s: 300.0,
            max_s: 1800.0,
            extend_s: 120.0,
            fan_after_abort: true,
            mode: PurgeMode::Fixed,
        };
        let bounds = Bounds {
            slope_per_min: 1.0,
            std: 1.0,
            offset: 1.0,
        };
        let gate = GateRules {
            window_s: 30.0,
            hold_s: 20.0,
            timeout_s: 600.0,
            on_timeout: OnTimeout::ExtendPurge,
            reference: ReferencePolicy::LastPass,
            drift_budget: 4.0,
            mox: bounds,
            hcho: bounds,
        };
        assert_eq!(
            PurgeChoice::for_trial(&purge, &gate, &[900.0]),
            PurgeChoice::fixed(300.0)
        );
        purge.mode = PurgeMode::Adaptive;
        let seconds = |r: &[f64]| PurgeChoice::for_trial(&purge, &gate, r).seconds;
        // A day's first trial: the shortest purge.
        assert_eq!(seconds(&[]), 300.0);
        // Median 700 s less window 30 and hold 20; of an even count, the mean of the middle two.
        assert_eq!(seconds(&[400.0, 900.0, 700.0]), 650.0);
        assert_eq!(seconds(&[400.0, 900.0, 700.0, 500.0]), 550.0);
        // Within min_s and max_s.
        assert_eq!(seconds(&[320.0]), 300.0);
        assert_eq!(seconds(&[5000.0]), 1800.0);
        // The choice keeps what it came from, for the journal and the recording.
        let c = PurgeChoice::for_trial(&purge, &gate, &[400.0]);
        assert_eq!(c.day_recoveries_s, Some(vec![400.0]));
    }
}
