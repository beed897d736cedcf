//! What one trial's figure shows, read from its recording alone: the phases as spans, the
//! waypoint dwells, the gate's window and pass, the gaps, and each array's gas channels less
//! their clean air. Pure: the figure (`trial`) only draws this.
//!
//! Times are seconds from the recording's first message. The clean air an array's values are
//! shown against is the mean over the gate's window as it passed (the very reference the gate
//! judged), or, for a recording that does not say its window, the mean of the samples just
//! before `present` that the dataset build takes (DESIGN section 7). HCHO is shown as the
//! build's trailing mean (1 s at 10 Hz): the electrochemical cell's raw noise would hide the
//! MOx curves drawn over it; the MOx channels are shown raw.

use scensory_dataset::PreprocessConfig;
use scensory_dataset::pipeline::preprocess::trailing_mean;
use scensory_dataset::recording::{EventKind, Phase, Recording};
use scensory_labeling::{GAS_CHANNELS, MOX_CHANNELS, Timestamp};

/// One phase as it ran.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    /// Which phase.
    pub phase: Phase,
    /// Start (s).
    pub start_s: f64,
    /// End (s; the recording's end for a phase left open).
    pub end_s: f64,
}

/// A waypoint's dwell: the arm arrived, then left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dwell {
    /// The waypoint's index in the trial's plan.
    pub waypoint: i32,
    /// Arrival (s).
    pub arrive_s: f64,
    /// Departure (s; the end of `present` or of the recording if none was recorded).
    pub leave_s: f64,
    /// The dish centre in `bed` over the dwell (m; the mean of the recorded poses), if any
    /// pose was recorded then: where the waypoint was actually presented.
    pub dish_m: Option<[f64; 3]>,
}

/// The baseline gate's pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GatePass {
    /// When every array passed (s).
    pub pass_s: f64,
    /// The gate's sliding window (s), if the recording says (older recordings do not).
    pub window_s: Option<f64>,
}

/// One array's gas channels, less their clean air.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayTrace {
    /// The array's id.
    pub id: u8,
    /// The clean air subtracted, per gas channel (sensor units).
    pub clean_air: [f64; GAS_CHANNELS],
    /// Runs of samples without a gap longer than the split limit: (s, values less clean air).
    pub runs: Vec<Vec<(f64, [f64; GAS_CHANNELS])>>,
}

/// One trial's figure, as data.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialTrace {
    /// From the first message to the last (s).
    pub duration_s: f64,
    /// The phases in the order they began (a gate that timed out gives a second purge).
    pub phases: Vec<Span>,
    /// The waypoint dwells in order.
    pub dwells: Vec<Dwell>,
    /// The gate's (last) pass.
    pub gate: Option<GatePass>,
    /// Where an array's firmware sequence skipped or its link dropped (s).
    pub gaps: Vec<f64>,
    /// Per array, in id order.
    pub arrays: Vec<ArrayTrace>,
}

impl TrialTrace {
    /// Reads `rec`'s figure with the dataset build's settings `pre`: runs of samples are split
    /// where consecutive samples of an array lie more than its `max_gap_s` apart, HCHO is its
    /// trailing mean over `mean_samples`, and the clean air before `present` is its
    /// `baseline_samples`.
    pub fn new(rec: &Recording, pre: &PreprocessConfig) -> Self {
        let first = first_stamp(rec);
        let at = |t: Timestamp| t.seconds_since(first);
        let last = rec
            .samples
            .iter()
            .map(|s| s.0)
            .chain(rec.events.iter().map(|e| e.0))
            .max()
            .unwrap_or(first);
        let duration_s = at(last);
        let mut phases: Vec<Span> = Vec::new();
        let mut dwells: Vec<Dwell> = Vec::new();
        let mut gate = None;
        let mut gaps = Vec::new();
        for (t, e) in &rec.events {
            let s = at(*t);
            match e.event_kind() {
                Some(EventKind::PhaseStart) => {
                    close(&mut phases, s);
                    if let Some(phase) = e.trial_phase() {
                        phases.push(Span {
                            phase,
                            start_s: s,
                            end_s: f64::NAN,
                        });
                    }
                }
                Some(EventKind::PhaseEnd | EventKind::Stop) => close(&mut phases, s),
                Some(EventKind::WaypointArrive) => dwells.push(Dwell {
                    waypoint: e.waypoint,
                    arrive_s: s,
                    leave_s: f64::NAN,
                    dish_m: None,
                }),
                Some(EventKind::WaypointLeave) => {
                    if let Some(d) = dwells.last_mut().filter(|d| d.leave_s.is_nan()) {
                        d.leave_s = s;
                    }
                }
                Some(EventKind::BaselineReached) => {
                    gate = Some(GatePass {
                        pass_s: s,
                        window_s: window_of(&e.detail),
                    });
                }
                Some(EventKind::Gap | EventKind::LinkDown) => gaps.push(s),
                _ => {}
            }
        }
        close(&mut phases, duration_s);
        let present = phases.iter().find(|p| p.phase == Phase::Present).copied();
        for d in &mut dwells {
            if d.leave_s.is_nan() {
                d.leave_s = present.map_or(duration_s, |p| p.end_s);
            }
            d.dish_m = mean_pose(rec, first, d.arrive_s, d.leave_s);
        }
        let arrays = array_ids(rec)
            .into_iter()
            .map(|id| {
                let values: Vec<(f64, [f64; GAS_CHANNELS])> = rec
                    .samples
                    .iter()
                    .filter(|(_, m)| m.array_id == id)
                    .map(|(t, m)| (at(*t), m.gas.map(f64::from)))
                    .collect();
                let present_s = present.map(|p| p.start_s);
                let clean_air = clean_air(&values, gate, present_s, pre.baseline_samples);
                let mut runs = runs(&values, &clean_air, pre.max_gap_s);
                for run in &mut runs {
                    smooth_hcho(run, pre.mean_samples);
                }
                ArrayTrace {
                    id,
                    clean_air,
                    runs,
                }
            })
            .collect();
        Self {
            duration_s,
            phases,
            dwells,
            gate,
            gaps,
            arrays,
        }
    }
}

/// The earliest stamp of the recording's samples and events.
fn first_stamp(rec: &Recording) -> Timestamp {
    rec.samples
        .iter()
        .map(|s| s.0)
        .chain(rec.events.iter().map(|e| e.0))
        .min()
        .unwrap_or_default()
}

/// Ends the open phase, if any, at `s`.
fn close(phases: &mut [Span], s: f64) {
    if let Some(p) = phases.last_mut().filter(|p| p.end_s.is_nan()) {
        p.end_s = s;
    }
}

/// The mean of `rec`'s dish poses from `from_s` to `to_s` after `first`.
fn mean_pose(rec: &Recording, first: Timestamp, from_s: f64, to_s: f64) -> Option<[f64; 3]> {
    let mut sum = [0.0; 3];
    let mut n = 0usize;
    for (t, p) in &rec.poses {
        let s = t.seconds_since(first);
        if s >= from_s && s <= to_s {
            n += 1;
            for (a, b) in sum.iter_mut().zip(p) {
                *a += b;
            }
        }
    }
    (n > 0).then(|| sum.map(|a| a / n as f64))
}

/// The gate's window from a `baseline_reached` event's detail.
fn window_of(detail: &str) -> Option<f64> {
    serde_json::from_str::<serde_json::Value>(detail)
        .ok()?
        .get("window_s")?
        .as_f64()
        .filter(|w| w.is_finite() && *w > 0.0)
}

/// The arrays with samples, in id order.
fn array_ids(rec: &Recording) -> Vec<u8> {
    let mut ids: Vec<u8> = rec.samples.iter().map(|s| s.1.array_id).collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// The clean air of one array's `values`: the mean over the gate's window as it passed, else
/// over the samples just before `present_s`, else zero.
fn clean_air(
    values: &[(f64, [f64; GAS_CHANNELS])],
    gate: Option<GatePass>,
    present_s: Option<f64>,
    before_present: usize,
) -> [f64; GAS_CHANNELS] {
    let in_window: Vec<&[f64; GAS_CHANNELS]> = match gate {
        Some(GatePass {
            pass_s,
            window_s: Some(w),
        }) => values
            .iter()
            .filter(|(t, _)| *t > pass_s - w && *t <= pass_s)
            .map(|(_, v)| v)
            .collect(),
        _ => Vec::new(),
    };
    let chosen = if in_window.is_empty() {
        let before = present_s.map_or(0, |p| values.partition_point(|(t, _)| *t < p));
        values[before.saturating_sub(before_present)..before]
            .iter()
            .map(|(_, v)| v)
            .collect()
    } else {
        in_window
    };
    let mut mean = [0.0; GAS_CHANNELS];
    if chosen.is_empty() {
        return mean;
    }
    for v in &chosen {
        for (m, x) in mean.iter_mut().zip(v.iter()) {
            *m += x;
        }
    }
    mean.map(|m| m / chosen.len() as f64)
}

/// HCHO of one run as its trailing mean over `n` samples.
fn smooth_hcho(run: &mut [(f64, [f64; GAS_CHANNELS])], n: usize) {
    let raw: Vec<f64> = run.iter().map(|(_, v)| v[MOX_CHANNELS]).collect();
    for ((_, v), m) in run.iter_mut().zip(trailing_mean(&raw, n)) {
        v[MOX_CHANNELS] = m;
    }
}

/// `values` less `clean_air`, split where two samples lie more than `split_gap_s` apart.
fn runs(
    values: &[(f64, [f64; GAS_CHANNELS])],
    clean_air: &[f64; GAS_CHANNELS],
    split_gap_s: f64,
) -> Vec<Vec<(f64, [f64; GAS_CHANNELS])>> {
    let mut out: Vec<Vec<(f64, [f64; GAS_CHANNELS])>> = Vec::new();
    let mut previous = f64::NEG_INFINITY;
    for (t, v) in values {
        if out.is_empty() || t - previous > split_gap_s {
            out.push(Vec::new());
        }
        previous = *t;
        if let Some(run) = out.last_mut() {
            let mut less = *v;
            for (x, c) in less.iter_mut().zip(clean_air) {
                *x -= c;
            }
            run.push((*t, less));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use scensory_dataset::recording::msg::{ArraySample, TrialEvent};

    const S: u64 = Timestamp::SECOND_NS;

    /// The build's defaults (trailing mean 10, 5 samples before present) with `max_gap_s`.
    fn pre(max_gap_s: f64) -> PreprocessConfig {
        PreprocessConfig {
            max_gap_s,
            ..PreprocessConfig::default()
        }
    }

    fn event(
        t_s: u64,
        kind: EventKind,
        phase: Phase,
        waypoint: Option<usize>,
        detail: serde_json::Value,
    ) -> (Timestamp, TrialEvent) {
        let t = Timestamp::from_ns(1_000 * S + t_s * S);
        (
            t,
            TrialEvent::new(t, "d01-s01", kind, phase, waypoint, &detail),
        )
    }

    /// A 60 s trial: purge 0-10, baseline 10-30 (the gate passes at 30 with a 10 s window),
    /// load 30-32, present 32-50 (waypoint 0 at 35-45), unload 50-60; array 1 reads 2.0 on every
    /// channel until 30 s, then 5.0, and loses 3 s at 40-43.
    fn recording(window: bool) -> Recording {
        let detail = if window {
            serde_json::json!({ "window_s": 10.0 })
        } else {
            serde_json::json!({})
        };
        let mut rec = Recording {
            events: vec![
                event(
                    0,
                    EventKind::PhaseStart,
                    Phase::Purge,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    10,
                    EventKind::PhaseEnd,
                    Phase::Purge,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    10,
                    EventKind::PhaseStart,
                    Phase::Baseline,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    30,
                    EventKind::BaselineReached,
                    Phase::Baseline,
                    None,
                    detail,
                ),
                event(
                    30,
                    EventKind::PhaseEnd,
                    Phase::Baseline,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    30,
                    EventKind::PhaseStart,
                    Phase::Load,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    32,
                    EventKind::PhaseEnd,
                    Phase::Load,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    32,
                    EventKind::PhaseStart,
                    Phase::Present,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    35,
                    EventKind::WaypointArrive,
                    Phase::Present,
                    Some(0),
                    serde_json::json!({}),
                ),
                event(
                    40,
                    EventKind::Gap,
                    Phase::Present,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    45,
                    EventKind::WaypointLeave,
                    Phase::Present,
                    Some(0),
                    serde_json::json!({}),
                ),
                event(
                    50,
                    EventKind::PhaseEnd,
                    Phase::Present,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    50,
                    EventKind::PhaseStart,
                    Phase::Unload,
                    None,
                    serde_json::json!({}),
                ),
                event(
                    60,
                    EventKind::PhaseEnd,
                    Phase::Unload,
                    None,
                    serde_json::json!({}),
                ),
            ],
            ..Recording::default()
        };
        for tenth in 0..600u64 {
            let t_s = tenth as f64 / 10.0;
            if (40.0..43.0).contains(&t_s) {
                continue;
            }
            let v = if t_s <= 30.0 { 2.0 } else { 5.0 };
            let t = Timestamp::from_ns(1_000 * S + tenth * S / 10);
            // The dish at the waypoint from 35 s to 45 s, elsewhere before and after (values
            // exact in binary, so the mean is exact).
            let at_waypoint = (35.0..=45.0).contains(&t_s);
            rec.poses.push((
                t,
                if at_waypoint {
                    [0.5, 0.25, 0.375]
                } else {
                    [9.0, 9.0, 9.0]
                },
            ));
            rec.samples.push((
                t,
                ArraySample::new(t, 1, tenth as u32, &[v, v, v, v, v, v, v, 40.0, 21.0]),
            ));
        }
        rec
    }

    #[test]
    fn phases_dwells_gate_and_gaps_by_hand() {
        let t = TrialTrace::new(&recording(true), &pre(0.5));
        let spans: Vec<(Phase, f64, f64)> = t
            .phases
            .iter()
            .map(|p| (p.phase, p.start_s, p.end_s))
            .collect();
        assert_eq!(
            spans,
            vec![
                (Phase::Purge, 0.0, 10.0),
                (Phase::Baseline, 10.0, 30.0),
                (Phase::Load, 30.0, 32.0),
                (Phase::Present, 32.0, 50.0),
                (Phase::Unload, 50.0, 60.0),
            ]
        );
        assert_eq!(
            t.dwells,
            vec![Dwell {
                waypoint: 0,
                arrive_s: 35.0,
                leave_s: 45.0,
                dish_m: Some([0.5, 0.25, 0.375]),
            }]
        );
        assert_eq!(
            t.gate,
            Some(GatePass {
                pass_s: 30.0,
                window_s: Some(10.0)
            })
        );
        assert_eq!(t.gaps, vec![40.0]);
        assert!((t.duration_s - 60.0).abs() < 1e-9);
    }

    #[test]
    fn values_are_shown_against_the_gate_window_and_split_at_gaps() {
        let t = TrialTrace::new(&recording(true), &pre(0.5));
        let [a] = t.arrays.as_slice() else {
            panic!("one array, got {}", t.arrays.len());
        };
        assert_eq!(a.id, 1);
        // The window (20, 30] holds only 2.0 readings.
        assert!(
            a.clean_air.iter().all(|c| (c - 2.0).abs() < 1e-12),
            "{:?}",
            a.clean_air
        );
        assert_eq!(a.runs.len(), 2, "split at the 3 s gap");
        assert!((a.runs[0].last().map_or(0.0, |p| p.0) - 39.9).abs() < 1e-9);
        assert!((a.runs[1][0].0 - 43.0).abs() < 1e-9);
        assert!((a.runs[1][0].1[0] - 3.0).abs() < 1e-12, "5.0 less 2.0");
    }

    #[test]
    fn hcho_is_the_trailing_mean_of_ten_within_a_run() {
        let mut rec = recording(true);
        // HCHO alternates 0 and 10 from 50 s: its trailing mean of ten is 5 once ten are in.
        for (i, (t, m)) in rec.samples.iter_mut().enumerate() {
            if t.as_ns() >= 1_050 * S {
                m.gas[6] = if i % 2 == 0 { 0.0 } else { 10.0 };
            }
        }
        let t = TrialTrace::new(&rec, &pre(0.5));
        let last = t.arrays[0].runs[1].last().map(|p| p.1).unwrap_or_default();
        assert!((last[6] - (5.0 - 2.0)).abs() < 1e-9, "{last:?}");
        assert!((last[0] - 3.0).abs() < 1e-12, "MOx stays raw");
    }

    #[test]
    fn without_a_window_the_five_samples_before_present_are_the_clean_air() {
        let t = TrialTrace::new(&recording(false), &pre(0.5));
        assert_eq!(t.gate.and_then(|g| g.window_s), None);
        // 31.5-31.9 s: 5.0 each.
        assert!(
            t.arrays[0]
                .clean_air
                .iter()
                .all(|c| (c - 5.0).abs() < 1e-12)
        );
        // No gap split at a limit longer than the gap.
        assert_eq!(
            TrialTrace::new(&recording(false), &pre(5.0)).arrays[0]
                .runs
                .len(),
            1
        );
    }

    #[test]
    fn an_empty_recording_gives_an_empty_trace() {
        let t = TrialTrace::new(&Recording::default(), &pre(0.5));
        assert!(t.phases.is_empty() && t.arrays.is_empty() && t.gate.is_none());
        assert_eq!(t.duration_s, 0.0);
    }
}
