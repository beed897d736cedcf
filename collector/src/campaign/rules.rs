//! The purge and baseline-gate rules (`[purge]`, `[baseline]`): the raw tables, the typed
//! [`PurgeRules`] (with how long a trial purges before its gate, [`PurgeMode`]) and
//! [`GateRules`] (with what a gate timeout does, [`OnTimeout`], and which clean-air reference
//! its offset bound is measured from, [`ReferencePolicy`]), and their checks. What the gate
//! computes is the engine's ([`crate::engine::gate`]).

use super::checks::Checks;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
enum FanSafeState {
    On,
    Off,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPurge {
    min_s: Option<f64>,
    max_s: Option<f64>,
    extend_s: Option<f64>,
    fan_after_abort: Option<FanSafeState>,
    mode: Option<PurgeMode>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBaseline {
    window_s: Option<f64>,
    hold_s: Option<f64>,
    timeout_s: Option<f64>,
    on_timeout: Option<OnTimeout>,
    reference: Option<ReferencePolicy>,
    drift_budget: Option<f64>,
    mox: Option<RawBounds>,
    hcho: Option<RawBounds>,
}

/// How long a trial purges before its first gate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PurgeMode {
    /// `purge.min_s`, every trial.
    #[default]
    Fixed,
    /// From the day's recovery times so far: their median less the gate's window and hold
    /// (the part of a recovery spent waiting for a box the fan could have cleared), within
    /// `purge.min_s` and `purge.max_s`; `purge.min_s` for a day's first trial. Each choice is
    /// journaled with the recoveries it came from.
    Adaptive,
}

/// Which clean-air reference the gate's offset bound is measured from.
///
/// A baseline creeps over a day on a real rig as on the twin: the box's acrylic takes up
/// volatiles during exposures and gives them back for hours (the sink effect of indoor-air
/// studies), and MOx baselines drift with the sensors' warm-up and the box's climate. Against
/// the morning's reference the late trials of a long day fail on offset alone, with slope and
/// noise long settled; against the last passing baseline they pass, while the drift budget
/// still bounds how far the day's clean air may move in all.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferencePolicy {
    /// The last passing gate of the day (the day's first sets it): each trial's offset is
    /// checked against the baseline before it, and the day's drift from its first reference
    /// must stay within `baseline.drift_budget` offset bounds.
    #[default]
    LastPass,
    /// The day's first passing gate, for every trial of the day.
    Day,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBounds {
    slope_per_min: Option<f64>,
    std: Option<f64>,
    offset: Option<f64>,
}

/// What the run engine does when the baseline gate does not pass within `timeout_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnTimeout {
    /// Purge again for `purge.extend_s`, then retry the gate (up to `purge.max_s` in all).
    #[default]
    ExtendPurge,
    /// Skip the trial (recorded as skipped) and go on with the next.
    Skip,
    /// Stop the campaign.
    Abort,
}

impl OnTimeout {
    /// The word in campaign files and in the recorded `fault` event's `action`.
    pub fn as_str(self) -> &'static str {
        match self {
            OnTimeout::ExtendPurge => "extend_purge",
            OnTimeout::Skip => "skip",
            OnTimeout::Abort => "abort",
        }
    }
}

impl std::fmt::Display for OnTimeout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

/// Purge rules.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PurgeRules {
    /// Shortest purge before a trial (s).
    pub min_s: f64,
    /// Most purge time one trial may take, extensions included (s).
    pub max_s: f64,
    /// One extension when the baseline gate times out (s).
    pub extend_s: f64,
    /// The fan's safe state when a run stops or aborts: `true` = on.
    pub fan_after_abort: bool,
    /// How long a trial purges before its first gate.
    pub mode: PurgeMode,
}

/// Baseline-gate bounds for one kind of gas channel, over the sliding window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bounds {
    /// Largest absolute slope (sensor units per minute).
    pub slope_per_min: f64,
    /// Largest standard deviation (sensor units).
    pub std: f64,
    /// Largest absolute offset from the day's clean-air reference (sensor units).
    pub offset: f64,
}

/// The baseline gate (DESIGN section 5, phase 2).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GateRules {
    /// Sliding window (s).
    pub window_s: f64,
    /// How long every array must pass continuously (s).
    pub hold_s: f64,
    /// How long to wait for the gate (s).
    pub timeout_s: f64,
    /// What to do when it times out.
    pub on_timeout: OnTimeout,
    /// Which reference the offset bound is measured from.
    pub reference: ReferencePolicy,
    /// With [`ReferencePolicy::LastPass`]: how far (in offset bounds) a window mean may lie
    /// from the day's first reference.
    pub drift_budget: f64,
    /// Bounds for the MOx channels (volts at the divider).
    pub mox: Bounds,
    /// Bounds for the HCHO channel (ppb).
    pub hcho: Bounds,
}

pub(super) fn check_purge(c: &mut Checks, raw: &RawPurge) -> PurgeRules {
    let min_s = c.positive("purge.min_s", raw.min_s.unwrap_or(300.0));
    let max_s = raw.max_s.unwrap_or(1800.0);
    if !(max_s.is_finite() && max_s >= min_s) {
        c.add(
            "purge.max_s",
            format!("must be at least purge.min_s ({min_s} s), got {max_s}"),
        );
    }
    let extend_s = c.positive("purge.extend_s", raw.extend_s.unwrap_or(120.0));
    PurgeRules {
        min_s,
        max_s,
        extend_s,
        fan_after_abort: !matches!(raw.fan_after_abort, Some(FanSafeState::Off)),
        mode: raw.mode.unwrap_or_default(),
    }
}

fn check_bounds(c: &mut Checks, field: &str, raw: Option<&RawBounds>, default: Bounds) -> Bounds {
    let get = |v: Option<f64>, d: f64| v.unwrap_or(d);
    let b = Bounds {
        slope_per_min: get(raw.and_then(|r| r.slope_per_min), default.slope_per_min),
        std: get(raw.and_then(|r| r.std), default.std),
        offset: get(raw.and_then(|r| r.offset), default.offset),
    };
    c.positive(&format!("{field}.slope_per_min"), b.slope_per_min);
    c.positive(&format!("{field}.std"), b.std);
    c.positive(&format!("{field}.offset"), b.offset);
    b
}

/// The default drift budget (offset bounds).
pub const DRIFT_BUDGET: f64 = 4.0;

pub(super) fn check_baseline(c: &mut Checks, raw: &RawBaseline) -> GateRules {
    let window_s = c.positive("baseline.window_s", raw.window_s.unwrap_or(30.0));
    let hold_s = c.non_negative("baseline.hold_s", raw.hold_s.unwrap_or(20.0));
    let timeout_s = c.positive("baseline.timeout_s", raw.timeout_s.unwrap_or(600.0));
    // The gate needs a full window and then the hold before it can pass.
    if timeout_s.is_finite() && timeout_s < window_s + hold_s {
        c.add(
            "baseline.timeout_s",
            format!(
                "must be at least window_s + hold_s ({} s): the gate cannot pass sooner",
                window_s + hold_s
            ),
        );
    }
    let drift_budget = raw.drift_budget.unwrap_or(DRIFT_BUDGET);
    if !(drift_budget.is_finite() && drift_budget >= 1.0) {
        c.add(
            "baseline.drift_budget",
            format!(
                "must be at least 1 (offset bounds the day's clean air may drift), got {drift_budget}"
            ),
        );
    }
    GateRules {
        window_s,
        hold_s,
        timeout_s,
        on_timeout: raw.on_timeout.unwrap_or_default(),
        reference: raw.reference.unwrap_or_default(),
        drift_budget,
        mox: check_bounds(
            c,
            "baseline.mox",
            raw.mox.as_ref(),
            // A few times the clean-air noise of the boards' MOx output (std about 0.012 V,
            // 30 s slopes within about 0.08 V/min), so only a recovering sensor fails; the
            // offset allows the 0.1-0.2 V a baseline wanders with the box climate in a day.
            Bounds {
                slope_per_min: 0.2,
                std: 0.03,
                offset: 0.25,
            },
        ),
        hcho: check_bounds(
            c,
            "baseline.hcho",
            raw.hcho.as_ref(),
            // The HCHO cell's noise is about 4 ppb.
            Bounds {
                slope_per_min: 10.0,
                std: 8.0,
                offset: 10.0,
            },
        ),
    }
}
