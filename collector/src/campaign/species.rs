//! The campaign's species and their physical samples (`[[species]]` with `samples`): the raw
//! table, the typed [`SpeciesSpec`], and its checks (ids unique and portable, every plate id
//! unique campaign-wide, culture dates that parse).

use super::checks::{Checks, check_id};
use super::date::Date;
use serde::{Deserialize, Serialize};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSpecies {
    id: String,
    name: Option<String>,
    #[serde(default)]
    samples: Vec<RawSample>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSample {
    id: String,
    cultured: Option<String>,
}

/// One physical sample (a culture plate).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampleSpec {
    /// Sample id, unique in the campaign.
    pub id: String,
    /// The day it was cultured, if known (culture ages count from it).
    pub cultured: Option<Date>,
}

/// One species and its samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SpeciesSpec {
    /// Species id (the label), unique in the campaign.
    pub id: String,
    /// Display name.
    pub name: String,
    /// Its plates, used round-robin.
    pub samples: Vec<SampleSpec>,
}

pub(super) fn known_list(species: &[SpeciesSpec]) -> String {
    species
        .iter()
        .map(|s| s.id.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The problems of running `species` on the simulated testbed: one per species the twin does
/// not model (a real rig collects any species; the twin knows the paper's five).
pub fn unsimulated(species: &[SpeciesSpec]) -> Vec<crate::Problem> {
    species
        .iter()
        .enumerate()
        .filter_map(|(i, s)| {
            scensory_sim::Species::by_id(&s.id).err().map(|e| {
                crate::Problem::new(
                    format!("species[{i}].id"),
                    format!("the simulator cannot run it: {e}"),
                )
            })
        })
        .collect()
}

pub(super) fn check_species(c: &mut Checks, raw: &[RawSpecies]) -> Vec<SpeciesSpec> {
    if raw.is_empty() {
        c.add("species", "at least one [[species]] is needed");
    }
    // (species index, sample index, id) of every sample so far: ids are unique campaign-wide,
    // since a recording names its plate without its species.
    let mut seen_samples: Vec<(usize, usize, &str)> = Vec::new();
    let mut out = Vec::with_capacity(raw.len());
    for (i, rs) in raw.iter().enumerate() {
        let f = format!("species[{i}]");
        check_id(c, &format!("{f}.id"), &rs.id);
        if let Some(j) = raw
            .get(..i)
            .and_then(|r| r.iter().position(|o| o.id == rs.id))
        {
            c.add(
                format!("{f}.id"),
                format!("duplicate species id `{}` (also species[{j}])", rs.id),
            );
        }
        let name = match &rs.name {
            Some(n) if n.trim().is_empty() => {
                c.add(format!("{f}.name"), "must not be blank");
                n.clone()
            }
            Some(n) => n.clone(),
            None => rs.id.clone(),
        };
        if rs.samples.is_empty() {
            c.add(
                format!("{f}.samples"),
                "at least one sample (a plate) is needed",
            );
        }
        let mut samples = Vec::with_capacity(rs.samples.len());
        for (k, s) in rs.samples.iter().enumerate() {
            let sf = format!("{f}.samples[{k}]");
            check_id(c, &format!("{sf}.id"), &s.id);
            if let Some((j, l, _)) = seen_samples.iter().find(|(_, _, id)| *id == s.id) {
                c.add(
                    format!("{sf}.id"),
                    format!(
                        "duplicate sample id `{}` (also species[{j}].samples[{l}])",
                        s.id
                    ),
                );
            }
            seen_samples.push((i, k, s.id.as_str()));
            let cultured = s.cultured.as_ref().and_then(|text| {
                let d = Date::parse(text);
                if d.is_none() {
                    c.add(
                        format!("{sf}.cultured"),
                        format!("`{text}` is not a date: use YYYY-MM-DD, 1970 or later"),
                    );
                }
                d
            });
            samples.push(SampleSpec {
                id: s.id.clone(),
                cultured,
            });
        }
        out.push(SpeciesSpec {
            id: rs.id.clone(),
            name,
            samples,
        });
    }
    out
}
