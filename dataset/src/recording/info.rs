//! The vocabulary a recording shares with everyone who reads it: the trial phases and event
//! kinds of `/scensory/events`, and the two metadata records, `scensory.trial` ([`TrialInfo`])
//! and `scensory.rig` ([`RigInfo`]). The collector writes these types and the dataset build,
//! `predict` and the tests read them back, so each word and field is spelt here once.
//!
//! Not here: the messages themselves ([`super::msg`]) or how they are written and read.

use serde::{Deserialize, Serialize};

/// The metadata record that describes the trial ([`TrialInfo`], as JSON under the key `json`).
pub const TRIAL_METADATA: &str = "scensory.trial";

/// The metadata record that describes the rig ([`RigInfo`], as JSON under the key `json`).
pub const RIG_METADATA: &str = "scensory.rig";

/// A trial phase (DESIGN section 5), in the order a trial runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Fan on, the box emptied of the last trial's air.
    Purge,
    /// Fan off, waiting for the baseline gate.
    Baseline,
    /// The operator mounts the sample.
    Load,
    /// The arm carries the dish through the waypoints.
    Present,
    /// The arm parks, the operator removes the sample.
    Unload,
}

impl Phase {
    /// Every phase, in trial order.
    pub const ALL: [Phase; 5] = [
        Phase::Purge,
        Phase::Baseline,
        Phase::Load,
        Phase::Present,
        Phase::Unload,
    ];

    /// The word recorded in events and in the `samples` table's `phase` column.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Purge => "purge",
            Phase::Baseline => "baseline",
            Phase::Load => "load",
            Phase::Present => "present",
            Phase::Unload => "unload",
        }
    }
}

impl std::fmt::Display for Phase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

impl std::str::FromStr for Phase {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Phase::ALL
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| format!("`{s}` is not a trial phase"))
    }
}

/// What a `/scensory/events` message says happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A phase began (closes the open chunk).
    PhaseStart,
    /// A phase ended (closes the open chunk).
    PhaseEnd,
    /// The arm reached a waypoint and dwells there.
    WaypointArrive,
    /// The arm leaves the waypoint.
    WaypointLeave,
    /// Every array passed the baseline gate.
    BaselineReached,
    /// The firmware sequence of an array skipped samples.
    Gap,
    /// An array's link dropped.
    LinkDown,
    /// An array's link came back.
    LinkUp,
    /// Something the trial handles or cannot (a baseline timeout, a device fault).
    Fault,
    /// The operator was asked to act.
    Operator,
    /// The trial was stopped (closes the open chunk).
    Stop,
}

impl EventKind {
    /// Every kind.
    pub const ALL: [EventKind; 11] = [
        EventKind::PhaseStart,
        EventKind::PhaseEnd,
        EventKind::WaypointArrive,
        EventKind::WaypointLeave,
        EventKind::BaselineReached,
        EventKind::Gap,
        EventKind::LinkDown,
        EventKind::LinkUp,
        EventKind::Fault,
        EventKind::Operator,
        EventKind::Stop,
    ];

    /// The word recorded in the event's `kind` field.
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::PhaseStart => "phase_start",
            EventKind::PhaseEnd => "phase_end",
            EventKind::WaypointArrive => "waypoint_arrive",
            EventKind::WaypointLeave => "waypoint_leave",
            EventKind::BaselineReached => "baseline_reached",
            EventKind::Gap => "gap",
            EventKind::LinkDown => "link_down",
            EventKind::LinkUp => "link_up",
            EventKind::Fault => "fault",
            EventKind::Operator => "operator",
            EventKind::Stop => "stop",
        }
    }

    /// Whether the recorder closes the open chunk after this event, so that what came before
    /// it survives a crash.
    pub fn is_boundary(self) -> bool {
        matches!(
            self,
            EventKind::PhaseStart | EventKind::PhaseEnd | EventKind::Stop
        )
    }
}

impl std::fmt::Display for EventKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

impl std::str::FromStr for EventKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        EventKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| format!("`{s}` is not an event kind"))
    }
}

/// Who mounted the sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OperatorKind {
    /// The twin's simulated operator.
    Simulated,
    /// A person at the prompt.
    Person,
}

/// The seeds a trial was planned from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrialSeeds {
    /// The campaign's seed.
    pub campaign: u64,
    /// The trial's own (derived) seed.
    pub trial: u64,
}

/// One planned waypoint of a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedWaypoint {
    /// The seeded dwell there (s).
    pub dwell_s: f64,
    /// The joint solution (rad), in the arm's joint order.
    pub joints_rad: Vec<f64>,
    /// The dish centre in `bed` (m).
    pub p_in_bed_m: [f64; 3],
}

/// The trial as a recording describes it (metadata `scensory.trial`): who, what and when, and
/// how it was planned. Only `trial_id` and `species` are required, so that imports of other
/// labs' bags ([`crate::legacy`]) and older recordings read too; unknown keys are ignored.
///
/// The fields are in alphabetical order so that the JSON keeps the key order recordings have
/// always had.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrialInfo {
    /// The campaign's name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub campaign: Option<String>,
    /// The culture's age at the trial (days), if known (written as `null` when not): on the
    /// date it ran, which for a day run late or early is not the plan's.
    #[serde(default)]
    pub culture_age_days: Option<f64>,
    /// The date the trial ran on, on the lab's calendar (`YYYY-MM-DD`), if recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub date: Option<String>,
    /// Campaign day (1-based; 0 when the source does not say).
    #[serde(default)]
    pub day: u32,
    /// Who mounted the sample.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operator: Option<OperatorKind>,
    /// The physical sample (plate) id.
    #[serde(default)]
    pub sample_id: String,
    /// The seeds the trial was planned from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds: Option<TrialSeeds>,
    /// Whether the twin recorded it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulated: Option<bool>,
    /// Slot in the day (1-based).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slot: Option<u32>,
    /// The software that recorded it, with its version.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub software: Option<String>,
    /// Species id (DESIGN section 3).
    pub species: String,
    /// The species' display name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub species_name: Option<String>,
    /// Trial id, unique across campaigns: `CAMPAIGN.SLOT` ([`scensory_labeling::trial_id`])
    /// for recordings of a campaign; as given for imports. See [`TrialInfo::qualified_id`].
    pub trial_id: String,
    /// The planned waypoints, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub waypoints: Vec<PlannedWaypoint>,
}

impl TrialInfo {
    /// A trial with only its id, species, sample and day known (an import).
    pub fn new(trial_id: &str, species: &str, sample_id: &str, day: u32) -> Self {
        Self {
            trial_id: trial_id.to_string(),
            species: species.to_string(),
            sample_id: sample_id.to_string(),
            day,
            ..Self::default()
        }
    }

    /// The trial's id across campaigns, which the dataset store keys it by. The rule, for
    /// recordings of every age:
    /// - `trial_id` as recorded when it already begins with `CAMPAIGN.` (recordings since the
    ///   campaign id became part of the trial id) or when no campaign is recorded (imports,
    ///   whose topic map names the id);
    /// - otherwise `CAMPAIGN.TRIAL_ID`: an older recording of a campaign, whose id was the
    ///   slot alone (`d01-s02`), gets the id a recording of today would carry.
    pub fn qualified_id(&self) -> String {
        match &self.campaign {
            Some(c) if !self.trial_id.starts_with(&format!("{c}.")) => {
                scensory_labeling::trial_id(c, &self.trial_id)
            }
            _ => self.trial_id.clone(),
        }
    }
}

/// The rig as a recording describes it (metadata `scensory.rig`), enough to recompute labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigInfo {
    /// Interior size (m).
    pub testbed_m: [f64; 3],
    /// Arm base pose in `bed`.
    pub arm_base: PoseInfo,
    /// Dish centre in `ee_gripper_link` (m).
    pub tool_offset_m: [f64; 3],
    /// Arrays.
    pub arrays: Vec<ArrayInfo>,
}

/// A position and yaw in `bed`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseInfo {
    /// Position (m).
    pub position_m: [f64; 3],
    /// Yaw (rad).
    pub yaw_rad: f64,
}

/// One array's pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArrayInfo {
    /// Id.
    pub id: u8,
    /// Centre (m).
    pub position_m: [f64; 3],
    /// Facing yaw (rad).
    pub yaw_rad: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_and_kinds_round_trip_their_words() {
        for p in Phase::ALL {
            assert_eq!(p.as_str().parse::<Phase>(), Ok(p));
            assert_eq!(
                serde_json::to_string(&p).unwrap_or_default(),
                format!("\"{p}\"")
            );
        }
        for k in EventKind::ALL {
            assert_eq!(k.as_str().parse::<EventKind>(), Ok(k));
        }
        assert!("lunch".parse::<Phase>().is_err());
        assert!(Phase::Baseline < Phase::Present, "trial order");
    }

    #[test]
    fn trial_info_keeps_the_key_order_of_json_objects() {
        let t = TrialInfo {
            campaign: Some("c".into()),
            slot: Some(2),
            seeds: Some(TrialSeeds {
                campaign: 1,
                trial: 2,
            }),
            ..TrialInfo::new("d01-s02", "p513", "p513-a", 1)
        };
        let typed = serde_json::to_string(&t).unwrap_or_default();
        let value: serde_json::Value = serde_json::from_str(&typed).unwrap_or_default();
        // serde_json's objects sort their keys: the typed form must say the same bytes.
        assert_eq!(typed, value.to_string());
        let back: TrialInfo = serde_json::from_str(&typed).unwrap_or_default();
        assert_eq!(back, t);
    }

    #[test]
    fn the_qualified_id_puts_the_campaign_in_front_once() {
        let of = |campaign: Option<&str>, id: &str| TrialInfo {
            campaign: campaign.map(str::to_string),
            ..TrialInfo::new(id, "p513", "a", 1)
        };
        // Today's recordings: already qualified.
        assert_eq!(
            of(Some("spring"), "spring.d01-s02").qualified_id(),
            "spring.d01-s02"
        );
        // Older recordings of a campaign: the slot alone, qualified now.
        assert_eq!(
            of(Some("spring"), "d01-s02").qualified_id(),
            "spring.d01-s02"
        );
        // A campaign whose name is a prefix of another's is no shortcut.
        assert_eq!(
            of(Some("spr"), "spring.d01").qualified_id(),
            "spr.spring.d01"
        );
        // Imports name their own ids.
        assert_eq!(of(None, "d01-s02").qualified_id(), "d01-s02");
    }
}
