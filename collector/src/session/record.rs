//! What a collect session writes into each recording beside the streams: the trial and rig
//! metadata (`scensory.trial`, `scensory.rig`, typed in `scensory_dataset::recording`) and the
//! attachments (the campaign and rig files, the URDF), so a recording alone says where it came
//! from and what its labels mean.

use crate::campaign::{Campaign, PlannedTrial};
use scensory_arm::Rig;
use scensory_dataset::recording::{
    ArrayInfo, AttachmentFile, OperatorKind, PlannedWaypoint, PoseInfo, RigInfo, TrialInfo,
    TrialSeeds,
};

/// The rig description recordings carry (`scensory.rig`).
pub fn rig_info(rig: &Rig) -> RigInfo {
    RigInfo {
        testbed_m: rig.testbed_m,
        arm_base: PoseInfo {
            position_m: rig.base.position_m,
            yaw_rad: rig.base.yaw_rad,
        },
        tool_offset_m: rig.tool_offset_m,
        arrays: rig
            .arrays
            .iter()
            .map(|a| ArrayInfo {
                id: a.id,
                position_m: a.position_m,
                yaw_rad: a.yaw_rad,
            })
            .collect(),
    }
}

/// The trial as its recording describes it (`scensory.trial`).
pub(crate) fn trial_info(campaign: &Campaign, trial: &PlannedTrial, simulated: bool) -> TrialInfo {
    TrialInfo {
        campaign: Some(campaign.name.clone()),
        culture_age_days: trial.slot.culture_age_days,
        date: Some(trial.slot.date.to_string()),
        day: trial.slot.day,
        operator: Some(if simulated {
            OperatorKind::Simulated
        } else {
            OperatorKind::Person
        }),
        sample_id: trial.slot.sample.clone(),
        seeds: Some(TrialSeeds {
            campaign: campaign.seed,
            trial: trial.slot.seed,
        }),
        simulated: Some(simulated),
        slot: Some(trial.slot.slot),
        software: Some(concat!("scensory ", env!("CARGO_PKG_VERSION")).into()),
        species: trial.slot.species.clone(),
        species_name: Some(trial.slot.species_name.clone()),
        trial_id: scensory_labeling::trial_id(&campaign.name, &trial.slot.id),
        waypoints: trial
            .plan
            .waypoints
            .iter()
            .zip(&trial.dwell_s)
            .map(|(w, d)| PlannedWaypoint {
                dwell_s: *d,
                joints_rad: w.joints.0.to_vec(),
                p_in_bed_m: w.p_in_bed_m,
            })
            .collect(),
    }
}

/// The files every recording of `campaign` carries.
pub(crate) fn attachments(campaign: &Campaign) -> Vec<AttachmentFile> {
    vec![
        AttachmentFile {
            name: "campaign.toml".into(),
            media_type: "application/toml".into(),
            data: campaign.campaign_toml.as_bytes().to_vec(),
        },
        AttachmentFile {
            name: "rig.toml".into(),
            media_type: "application/toml".into(),
            data: campaign.rig_toml.as_bytes().to_vec(),
        },
        AttachmentFile {
            name: "wx200.urdf".into(),
            media_type: "application/xml".into(),
            data: scensory_arm::model::WX200_URDF.as_bytes().to_vec(),
        },
    ]
}
