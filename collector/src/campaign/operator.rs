//! What the operator is asked (`[operator]`): the load and unload prompts with their
//! placeholders, filled from a trial's slot, and the usual times they take: the raw table, the
//! typed [`OperatorSpec`], and its checks (no blank prompt, no unknown placeholder).

use super::checks::Checks;
use super::slots::TrialSlot;
use serde::{Deserialize, Serialize};

/// Default operator prompts.
const LOAD_PROMPT: &str =
    "Mount {sample} ({species_name}) uncovered on the dish holder and close the box.";

const UNLOAD_PROMPT: &str = "Remove {sample} and close the box.";

/// The placeholders an operator prompt may use.
pub const PLACEHOLDERS: [&str; 6] = ["trial", "species", "species_name", "sample", "day", "slot"];

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawOperator {
    load: Option<String>,
    unload: Option<String>,
    load_s: Option<f64>,
    unload_s: Option<f64>,
}

/// What the operator is asked to do, and how long it usually takes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OperatorSpec {
    /// Prompt before `present`; may use the [`PLACEHOLDERS`] in braces.
    pub load_prompt: String,
    /// Prompt after `present`.
    pub unload_prompt: String,
    /// Usual time to load (s), for estimates.
    pub load_s: f64,
    /// Usual time to unload (s), for estimates.
    pub unload_s: f64,
}

impl OperatorSpec {
    /// The load prompt for the trial in slot `t`.
    pub fn load_text(&self, t: &TrialSlot) -> String {
        fill(&self.load_prompt, |name| placeholder(t, name))
    }

    /// The unload prompt for the trial in slot `t`.
    pub fn unload_text(&self, t: &TrialSlot) -> String {
        fill(&self.unload_prompt, |name| placeholder(t, name))
    }
}

fn placeholder(t: &TrialSlot, name: &str) -> Option<String> {
    Some(match name {
        "trial" => t.id.clone(),
        "species" => t.species.clone(),
        "species_name" => t.species_name.clone(),
        "sample" => t.sample.clone(),
        "day" => t.day.to_string(),
        "slot" => t.slot.to_string(),
        _ => return None,
    })
}

/// Replaces every `{name}` that `value` knows; anything else (unknown names, lone braces) is
/// kept as written.
fn fill(template: &str, mut value: impl FnMut(&str) -> Option<String>) -> String {
    let mut out = String::with_capacity(template.len() + 32);
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        let (head, tail) = rest.split_at(open);
        out.push_str(head);
        let name_end = tail.find('}');
        match name_end.and_then(|end| tail.get(1..end).map(|n| (end, n))) {
            Some((end, name)) if !name.contains('{') => {
                match value(name) {
                    Some(v) => out.push_str(&v),
                    None => out.push_str(tail.get(..=end).unwrap_or_default()),
                }
                rest = tail.get(end + 1..).unwrap_or_default();
            }
            _ => {
                out.push('{');
                rest = tail.get(1..).unwrap_or_default();
            }
        }
    }
    out.push_str(rest);
    out
}

/// The `{name}`s in `template` that are not [`PLACEHOLDERS`].
fn unknown_placeholders(template: &str) -> Vec<String> {
    let mut unknown = Vec::new();
    fill(template, |name| {
        if !PLACEHOLDERS.contains(&name) {
            unknown.push(name.to_string());
        }
        Some(String::new())
    });
    unknown
}

pub(super) fn check_operator(c: &mut Checks, raw: &RawOperator) -> OperatorSpec {
    let mut prompt = |field: &str, given: &Option<String>, default: &str| {
        let text = given.clone().unwrap_or_else(|| default.to_string());
        if text.trim().is_empty() {
            c.add(field, "must not be blank");
        }
        for name in unknown_placeholders(&text) {
            c.add(
                field,
                format!(
                    "unknown placeholder `{{{name}}}` (known: {})",
                    PLACEHOLDERS.map(|p| format!("{{{p}}}")).join(", ")
                ),
            );
        }
        text
    };
    let load_prompt = prompt("operator.load", &raw.load, LOAD_PROMPT);
    let unload_prompt = prompt("operator.unload", &raw.unload, UNLOAD_PROMPT);
    OperatorSpec {
        load_prompt,
        unload_prompt,
        load_s: c.non_negative("operator.load_s", raw.load_s.unwrap_or(60.0)),
        unload_s: c.non_negative("operator.unload_s", raw.unload_s.unwrap_or(30.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_replaces_known_names_and_keeps_the_rest() {
        let v = |n: &str| match n {
            "sample" => Some("p513-a".to_string()),
            "day" => Some("2".to_string()),
            _ => None,
        };
        assert_eq!(
            fill("Mount {sample} on day {day}.", v),
            "Mount p513-a on day 2."
        );
        assert_eq!(fill("{nope} {sample}", v), "{nope} p513-a");
        assert_eq!(fill("a { b {sample} }", v), "a { b p513-a }");
        assert_eq!(fill("open {", v), "open {");
        assert_eq!(fill("", v), "");
    }

    #[test]
    fn unknown_placeholders_are_found() {
        assert!(unknown_placeholders(LOAD_PROMPT).is_empty());
        assert!(unknown_placeholders(UNLOAD_PROMPT).is_empty());
        assert_eq!(
            unknown_placeholders("{plate} {sample} {x}"),
            vec!["plate", "x"]
        );
    }
}
