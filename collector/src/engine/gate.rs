//! The baseline gate (DESIGN section 5): after a purge, a trial may present only once every
//! array has returned to clean air. For each gas channel of each array, over a sliding window,
//! the least-squares slope, the standard deviation and the offset of the window mean from a
//! clean-air reference must all be within bounds, on every array at once, continuously for
//! `hold_s`.
//!
//! The references are window means at passes ([`DayReferences`]): the day's first pass (there
//! is nothing to compare that one with, so its offset is not checked) and the last. The offset
//! is measured from the last pass, or from the day's first, as the rules'
//! [`ReferencePolicy`] says; under [`ReferencePolicy::LastPass`] the mean's distance from the
//! day's first reference must also stay within the drift budget. The gate is evaluated once per
//! simulated or real second, from the whole window: exact, and cheap at that rate.

use crate::campaign::{Bounds, GateRules, ReferencePolicy};
use scensory_labeling::{CHANNELS, GAS_CHANNELS, Timestamp};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};

/// Index of the HCHO cell among the gas channels; the others are MOx.
const HCHO: usize = 6;
/// How often the gate is evaluated (ns).
const EVALUATE_EVERY_NS: u64 = 1_000_000_000;

/// The day's clean-air reference: window means per array (rig order) and gas channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// Array ids, in the order of `means`.
    pub arrays: Vec<u8>,
    /// Window means, `[array][gas channel]`.
    pub means: Vec<[f64; GAS_CHANNELS]>,
}

/// A day's clean-air references: the window means of its first passing gate and of its last.
#[derive(Debug, Clone, PartialEq)]
pub struct DayReferences {
    /// The day's first pass.
    pub first: Reference,
    /// The last pass (the first, until another trial passes).
    pub last: Reference,
}

impl DayReferences {
    /// A day whose first pass gave `first`.
    pub fn new(first: Reference) -> Self {
        Self {
            last: first.clone(),
            first,
        }
    }

    /// Records a pass of `day` whose gate's window means were `means` in `days`: the day's
    /// first reference if it has none yet, else its last.
    pub fn record_pass(days: &mut BTreeMap<u32, DayReferences>, day: u32, means: Reference) {
        match days.get_mut(&day) {
            Some(d) => d.last = means,
            None => {
                days.insert(day, DayReferences::new(means));
            }
        }
    }

    /// How far the last reference lies from the first, in offset bounds of `rules` (the
    /// largest over arrays and gas channels): the day's drift so far.
    pub fn drift(&self, rules: &GateRules) -> f64 {
        let mut worst: f64 = 0.0;
        for (k, id) in self.last.arrays.iter().enumerate() {
            let first = self
                .first
                .arrays
                .iter()
                .position(|a| a == id)
                .and_then(|j| self.first.means.get(j));
            let (Some(first), Some(last)) = (first, self.last.means.get(k)) else {
                continue;
            };
            for c in 0..GAS_CHANNELS {
                let bound = if c == HCHO { &rules.hcho } else { &rules.mox };
                worst = worst.max((last[c] - first[c]).abs() / bound.offset);
            }
        }
        worst
    }
}

/// One gas channel's window statistics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ChannelStats {
    /// Least-squares slope (units per minute).
    pub slope_per_min: f64,
    /// Standard deviation (units).
    pub std: f64,
    /// Window mean minus the reference (units); 0 without a reference.
    pub offset: f64,
}

/// Which of a channel's statistics is furthest outside its bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Statistic {
    /// The least-squares slope.
    Slope,
    /// The standard deviation.
    Std,
    /// The offset from the reference.
    Offset,
    /// The distance from the day's first reference, against the drift budget.
    Drift,
}

impl Statistic {
    /// As messages name it.
    pub fn as_str(self) -> &'static str {
        match self {
            Statistic::Slope => "slope",
            Statistic::Std => "std",
            Statistic::Offset => "offset",
            Statistic::Drift => "drift",
        }
    }
}

/// Where one array stands.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArrayStatus {
    /// Array id.
    pub id: u8,
    /// The window is full and every gas channel is within bounds.
    pub pass: bool,
    /// The channel furthest outside (or closest to) its bounds, by name.
    pub worst_channel: &'static str,
    /// Which of its statistics that is.
    pub worst_statistic: Statistic,
    /// Its largest statistic relative to its bound (`<= 1` passes).
    pub worst_ratio: f64,
    /// Seconds of samples in the window.
    pub window_s: f64,
}

/// The gate's state after an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GateStatus {
    /// Per array.
    pub arrays: Vec<ArrayStatus>,
    /// How long all arrays have passed together (s).
    pub held_s: f64,
    /// The gate has passed (held for `hold_s`).
    pub passed: bool,
}

/// The gate's status as the live view publishes it: JSON on
/// [`topic::GATE`](scensory_dataset::recording::topic::GATE) at every evaluation, described by
/// [`LiveGate::JSON_SCHEMA`] (Foxglove plots `arrays[:]{id==3}.worst_ratio` from it).
#[derive(Debug, Clone, Serialize)]
pub struct LiveGate<'a> {
    /// Trial id.
    pub trial: &'a str,
    /// Where every array stands.
    #[serde(flatten)]
    pub status: &'a GateStatus,
}

impl LiveGate<'_> {
    /// The schema's name.
    pub const SCHEMA_NAME: &'static str = "scensory.GateStatus";
    /// The JSON Schema of the message (`worst_ratio` is null while a window fills).
    pub const JSON_SCHEMA: &'static str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "scensory.GateStatus",
  "type": "object",
  "properties": {
    "trial": {"type": "string"},
    "held_s": {"type": "number", "description": "how long every array has passed together (s)"},
    "passed": {"type": "boolean"},
    "arrays": {
      "type": "array",
      "items": {
        "type": "object",
        "properties": {
          "id": {"type": "integer"},
          "pass": {"type": "boolean"},
          "worst_channel": {"type": "string"},
          "worst_statistic": {"type": "string", "enum": ["slope", "std", "offset", "drift"]},
          "worst_ratio": {"type": ["number", "null"], "description": "<= 1 passes"},
          "window_s": {"type": "number"}
        },
        "required": ["id", "pass", "worst_channel", "worst_statistic", "worst_ratio", "window_s"]
      }
    }
  },
  "required": ["trial", "held_s", "passed", "arrays"]
}"#;
}

#[derive(Debug, Clone)]
struct Window {
    id: u8,
    samples: VecDeque<(Timestamp, [f64; GAS_CHANNELS])>,
}

/// The gate for one baseline phase.
#[derive(Debug, Clone)]
pub struct Gate {
    rules: GateRules,
    windows: Vec<Window>,
    references: Option<DayReferences>,
    since: Option<Timestamp>,
    next_eval: Option<Timestamp>,
    status: GateStatus,
}

impl Gate {
    /// A gate over the arrays `ids` (rig order), checking offsets against the day's `references`
    /// if it has them.
    pub fn new(rules: GateRules, ids: &[u8], references: Option<DayReferences>) -> Self {
        Self {
            windows: ids
                .iter()
                .map(|&id| Window {
                    id,
                    samples: VecDeque::new(),
                })
                .collect(),
            status: GateStatus {
                arrays: Vec::new(),
                held_s: 0.0,
                passed: false,
            },
            rules,
            references,
            since: None,
            next_eval: None,
        }
    }

    /// Adds one sample (the nine channels; only the gas channels count).
    pub fn push(&mut self, array_id: u8, stamp: Timestamp, values: &[f64; 9]) {
        let window_ns = (self.rules.window_s * 1e9) as u64;
        if let Some(w) = self.windows.iter_mut().find(|w| w.id == array_id) {
            let mut gas = [0.0; GAS_CHANNELS];
            gas.copy_from_slice(&values[..GAS_CHANNELS]);
            w.samples.push_back((stamp, gas));
            while w
                .samples
                .front()
                .is_some_and(|(t, _)| t.as_ns() + window_ns < stamp.as_ns())
            {
                w.samples.pop_front();
            }
        }
    }

    /// Evaluates the gate at `now` if a second has passed since the last evaluation; returns
    /// the status when it was evaluated.
    pub fn evaluate(&mut self, now: Timestamp) -> Option<&GateStatus> {
        if self.next_eval.is_some_and(|t| now < t) {
            return None;
        }
        self.next_eval = Some(now.plus_ns(EVALUATE_EVERY_NS));
        let arrays: Vec<ArrayStatus> = self
            .windows
            .iter()
            .map(|w| {
                let of = |r: &Reference| {
                    r.arrays
                        .iter()
                        .position(|&id| id == w.id)
                        .and_then(|k| r.means.get(k).copied())
                };
                let (offset_from, drift_from) = match &self.references {
                    None => (None, None),
                    Some(r) => match self.rules.reference {
                        ReferencePolicy::LastPass => (of(&r.last), of(&r.first)),
                        ReferencePolicy::Day => (of(&r.first), None),
                    },
                };
                self.array_status(w, offset_from.as_ref(), drift_from.as_ref())
            })
            .collect();
        let all = !arrays.is_empty() && arrays.iter().all(|a| a.pass);
        if !all {
            self.since = None;
        } else if self.since.is_none() {
            self.since = Some(now);
        }
        let held_s = self.since.map_or(0.0, |s| now.seconds_since(s));
        self.status = GateStatus {
            arrays,
            held_s,
            passed: all && held_s >= self.rules.hold_s,
        };
        Some(&self.status)
    }

    /// The last evaluation.
    pub fn status(&self) -> &GateStatus {
        &self.status
    }

    /// The window means now: the day's reference when this is its first pass.
    pub fn means(&self) -> Reference {
        Reference {
            arrays: self.windows.iter().map(|w| w.id).collect(),
            means: self
                .windows
                .iter()
                .map(|w| std::array::from_fn(|c| stats(w, c, None).1))
                .collect(),
        }
    }

    /// An offset from the reference against its bound: either way from the day's first
    /// reference; from the last pass only above it, since a pass may come while the air still
    /// clears (so within a bound above clean air), and a baseline cleaner than that is clean.
    fn offset_ratio(&self, offset: f64, b: &Bounds) -> f64 {
        match self.rules.reference {
            ReferencePolicy::Day => offset.abs() / b.offset,
            ReferencePolicy::LastPass => offset.max(0.0) / b.offset,
        }
    }

    /// One array's status: each gas channel's statistics against its bounds, the offset from
    /// `reference` and the distance from `drift_from` (against the drift budget) where given.
    fn array_status(
        &self,
        w: &Window,
        reference: Option<&[f64; GAS_CHANNELS]>,
        drift_from: Option<&[f64; GAS_CHANNELS]>,
    ) -> ArrayStatus {
        let span_s = match (w.samples.front(), w.samples.back()) {
            (Some((a, _)), Some((b, _))) => b.seconds_since(*a),
            _ => 0.0,
        };
        // A window is full once it spans all but one sample interval of `window_s`.
        let full = span_s + 0.15 >= self.rules.window_s;
        let mut worst = (
            0usize,
            Statistic::Slope,
            if full { 0.0 } else { f64::INFINITY },
        );
        for c in 0..GAS_CHANNELS {
            let (s, mean) = stats(w, c, reference.map(|r| r[c]));
            let b: &Bounds = if c == HCHO {
                &self.rules.hcho
            } else {
                &self.rules.mox
            };
            let drift = drift_from.map_or(0.0, |d| {
                (mean - d[c]).abs() / (b.offset * self.rules.drift_budget)
            });
            for (statistic, ratio) in [
                (Statistic::Slope, s.slope_per_min.abs() / b.slope_per_min),
                (Statistic::Std, s.std / b.std),
                (Statistic::Offset, self.offset_ratio(s.offset, b)),
                (Statistic::Drift, drift),
            ] {
                let ratio = if ratio.is_finite() {
                    ratio
                } else {
                    f64::INFINITY
                };
                if ratio > worst.2 {
                    worst = (c, statistic, ratio);
                }
            }
        }
        ArrayStatus {
            id: w.id,
            pass: full && worst.2 <= 1.0,
            worst_channel: CHANNELS[worst.0],
            worst_statistic: worst.1,
            worst_ratio: worst.2,
            window_s: span_s,
        }
    }
}

/// Slope, std and offset of channel `c` in `w`, and its mean.
fn stats(w: &Window, c: usize, reference: Option<f64>) -> (ChannelStats, f64) {
    let n = w.samples.len() as f64;
    let Some((t0, _)) = w.samples.front() else {
        return (
            ChannelStats {
                slope_per_min: 0.0,
                std: 0.0,
                offset: 0.0,
            },
            f64::NAN,
        );
    };
    let (mut st, mut sy) = (0.0, 0.0);
    for (t, v) in &w.samples {
        st += t.seconds_since(*t0);
        sy += v[c];
    }
    let (mt, my) = (st / n, sy / n);
    let (mut stt, mut sty, mut syy) = (0.0, 0.0, 0.0);
    for (t, v) in &w.samples {
        let dt = t.seconds_since(*t0) - mt;
        let dy = v[c] - my;
        stt += dt * dt;
        sty += dt * dy;
        syy += dy * dy;
    }
    let slope = if stt > 0.0 { sty / stt } else { 0.0 };
    let std = if n > 1.0 {
        (syy / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (
        ChannelStats {
            slope_per_min: slope * 60.0,
            std,
            offset: reference.map_or(0.0, |r| my - r),
        },
        my,
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_live_gate_message_has_exactly_the_fields_its_schema_names() {
        let status = GateStatus {
            arrays: vec![ArrayStatus {
                id: 3,
                pass: false,
                worst_channel: "mox1",
                worst_statistic: Statistic::Offset,
                worst_ratio: f64::INFINITY,
                window_s: 2.5,
            }],
            held_s: 0.0,
            passed: false,
        };
        let value = serde_json::to_value(LiveGate {
            trial: "d01-s01",
            status: &status,
        })
        .unwrap_or_default();
        let schema: serde_json::Value =
            serde_json::from_str(LiveGate::JSON_SCHEMA).unwrap_or_default();
        let keys = |v: &serde_json::Value| -> Vec<String> {
            let mut k: Vec<String> = v
                .as_object()
                .map_or(Vec::new(), |o| o.keys().cloned().collect());
            k.sort();
            k
        };
        assert_eq!(keys(&value), keys(&schema["properties"]));
        assert_eq!(
            keys(&value["arrays"][0]),
            keys(&schema["properties"]["arrays"]["items"]["properties"])
        );
        // A filling window's ratio is infinite: JSON has no infinity, so it is null.
        assert!(value["arrays"][0]["worst_ratio"].is_null());
        assert_eq!(value["arrays"][0]["worst_statistic"], "offset");
    }

    use super::*;
    use crate::campaign::OnTimeout;

    fn rules() -> GateRules {
        GateRules {
            window_s: 10.0,
            hold_s: 3.0,
            timeout_s: 100.0,
            on_timeout: OnTimeout::Skip,
            reference: ReferencePolicy::LastPass,
            drift_budget: 4.0,
            mox: Bounds {
                slope_per_min: 0.06,
                std: 0.01,
                offset: 0.05,
            },
            hcho: Bounds {
                slope_per_min: 2.0,
                std: 2.0,
                offset: 5.0,
            },
        }
    }

    fn feed(g: &mut Gate, ids: &[u8], from_s: f64, to_s: f64, f: impl Fn(u8, f64) -> [f64; 9]) {
        let mut t = from_s;
        while t < to_s - 1e-9 {
            let stamp = Timestamp::from_ns((t * 1e9).round() as u64);
            for &id in ids {
                g.push(id, stamp, &f(id, t));
            }
            g.evaluate(stamp);
            t += 0.1;
        }
    }

    #[test]
    fn hand_checked_line_has_its_slope_and_std() {
        // y = 0.5 + 0.003 t over t = 0..9.9 s: slope 0.18 per minute; std of a uniform ramp of
        // 100 points 0.1 s apart is 0.003 * 0.1 * sqrt(100 * 101 / 12) = 0.008703.
        let mut g = Gate::new(rules(), &[0], None);
        feed(&mut g, &[0], 0.0, 10.0, |_, t| [0.5 + 0.003 * t; 9]);
        let (s, mean) = stats(&g.windows[0], 0, Some(0.5));
        assert!((s.slope_per_min - 0.18).abs() < 1e-9, "{s:?}");
        assert!((s.std - 0.003 * 0.1 * (100.0f64 * 101.0 / 12.0).sqrt()).abs() < 1e-9);
        assert!((mean - (0.5 + 0.003 * 4.95)).abs() < 1e-12);
        assert!((s.offset - 0.003 * 4.95).abs() < 1e-12);
    }

    #[test]
    fn passes_only_after_a_full_window_and_the_hold() {
        let ids = [0, 1];
        let mut g = Gate::new(rules(), &ids, None);
        feed(&mut g, &ids, 0.0, 9.0, |_, _| [1.0; 9]);
        assert!(!g.status().passed && g.status().arrays.iter().all(|a| !a.pass));
        feed(&mut g, &ids, 9.0, 11.5, |_, _| [1.0; 9]);
        assert!(g.status().arrays.iter().all(|a| a.pass));
        assert!(!g.status().passed, "hold not yet met: {:?}", g.status());
        feed(&mut g, &ids, 11.5, 14.0, |_, _| [1.0; 9]);
        assert!(g.status().passed, "{:?}", g.status());
    }

    #[test]
    fn one_drifting_array_holds_everyone_back() {
        let ids = [0, 1, 2];
        let mut g = Gate::new(rules(), &ids, None);
        // Array 2's MQ-136 still falls at 0.1 V/min: beyond the 0.06 bound.
        feed(&mut g, &ids, 0.0, 30.0, |id, t| {
            let mut v = [1.0; 9];
            if id == 2 {
                v[3] = 2.0 - 0.1 * t / 60.0;
            }
            v
        });
        let s = g.status();
        assert!(!s.passed);
        assert!(s.arrays[0].pass && s.arrays[1].pass && !s.arrays[2].pass);
        assert_eq!(s.arrays[2].worst_channel, "mq136");
        assert!((s.arrays[2].worst_ratio - 0.1 / 0.06).abs() < 1e-6);
    }

    #[test]
    fn offset_from_the_day_reference_is_checked() {
        let ids = [0];
        let reference = Reference {
            arrays: vec![0],
            means: vec![[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 10.0]],
        };
        let day = DayReferences::new(reference);
        let mut g = Gate::new(rules(), &ids, Some(day.clone()));
        // Flat, quiet, but HCHO sits 6 ppb above the morning's clean air (bound 5).
        feed(&mut g, &ids, 0.0, 20.0, |_, _| {
            let mut v = [1.0; 9];
            v[6] = 16.0;
            v
        });
        assert!(!g.status().passed);
        assert_eq!(g.status().arrays[0].worst_channel, "hcho");
        assert_eq!(g.status().arrays[0].worst_statistic, Statistic::Offset);
        let mut g = Gate::new(rules(), &ids, Some(day));
        feed(&mut g, &ids, 0.0, 20.0, |_, _| {
            let mut v = [1.0; 9];
            v[6] = 14.0;
            v
        });
        assert!(g.status().passed);
        assert!((g.means().means[0][6] - 14.0).abs() < 1e-12);
    }

    #[test]
    fn a_silent_array_never_passes() {
        let mut g = Gate::new(rules(), &[0, 1], None);
        feed(&mut g, &[0], 0.0, 30.0, |_, _| [1.0; 9]);
        assert!(!g.status().passed);
        assert!(!g.status().arrays[1].pass);
    }

    #[test]
    fn the_last_pass_is_the_reference_and_the_day_drift_is_budgeted() {
        let ids = [0];
        let at = |mox: f64| Reference {
            arrays: vec![0],
            means: vec![[mox, mox, mox, mox, mox, mox, 10.0]],
        };
        // The morning's clean air at 1.0 V, the last trial's at 1.15: the box's baseline crept.
        let day = DayReferences {
            first: at(1.0),
            last: at(1.15),
        };
        // By hand: drift of the last reference 0.15 / 0.05 = 3 offset bounds.
        assert!((day.drift(&rules()) - 3.0).abs() < 1e-9);
        let flat = |level: f64| {
            move |_: u8, _: f64| {
                let mut v = [level; 9];
                v[6] = 10.0;
                v
            }
        };
        // 1.19 V: 0.04 from the last pass (bound 0.05) and 0.19 from the morning, within the
        // budget of 4 x 0.05: passes, where the morning's reference alone would refuse it.
        let mut g = Gate::new(rules(), &ids, Some(day.clone()));
        feed(&mut g, &ids, 0.0, 20.0, flat(1.19));
        assert!(g.status().passed, "{:?}", g.status());
        let day_rules = GateRules {
            reference: ReferencePolicy::Day,
            ..rules()
        };
        let mut g = Gate::new(day_rules, &ids, Some(day.clone()));
        feed(&mut g, &ids, 0.0, 20.0, flat(1.19));
        let a = &g.status().arrays[0];
        assert!(!g.status().passed && a.worst_statistic == Statistic::Offset);
        assert!((a.worst_ratio - 0.19 / 0.05).abs() < 1e-6, "{a:?}");
        // 1.05 V: cleaner than the last pass by two bounds: clean (only above it counts).
        let mut g = Gate::new(rules(), &ids, Some(day.clone()));
        feed(&mut g, &ids, 0.0, 20.0, flat(1.05));
        assert!(g.status().passed, "{:?}", g.status());
        // 1.22 V after a last pass at 1.19: within one bound of it, but past the day's budget
        // (0.22 > 4 x 0.05).
        let later = DayReferences {
            first: at(1.0),
            last: at(1.19),
        };
        let mut g = Gate::new(rules(), &ids, Some(later));
        feed(&mut g, &ids, 0.0, 20.0, flat(1.22));
        let a = &g.status().arrays[0];
        assert!(
            !g.status().passed && a.worst_statistic == Statistic::Drift,
            "{a:?}"
        );
        assert!((a.worst_ratio - 0.22 / 0.2).abs() < 1e-6, "{a:?}");
    }
}
