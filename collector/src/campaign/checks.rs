//! What every campaign check shares: the list of problems found so far ([`Checks`], each
//! problem naming its field path) and the id rule for everything that becomes a file or folder
//! name. Not here: the checks themselves, which sit beside the types they check.

use crate::Problem;

/// Problems found so far.
#[derive(Debug, Default)]
pub(super) struct Checks {
    pub(super) problems: Vec<Problem>,
}

impl Checks {
    pub(super) fn add(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem::new(field, message));
    }

    /// `v`, after checking it is finite and above zero.
    pub(super) fn positive(&mut self, field: &str, v: f64) -> f64 {
        if !(v.is_finite() && v > 0.0) {
            self.add(field, format!("must be a positive number, got {v}"));
        }
        v
    }

    /// `v`, after checking it is finite and not negative.
    pub(super) fn non_negative(&mut self, field: &str, v: f64) -> f64 {
        if !(v.is_finite() && v >= 0.0) {
            self.add(field, format!("must be zero or more, got {v}"));
        }
        v
    }
}

/// Ids name folders, files and recordings, so they keep to the one id grammar
/// ([`scensory_labeling::check_id`]).
pub(super) fn check_id(c: &mut Checks, field: &str, id: &str) {
    if let Err(e) = scensory_labeling::check_id(id) {
        c.add(field, e.to_string());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_keep_to_a_portable_alphabet() {
        let mut c = Checks::default();
        for good in ["p513", "plate-513.a", "B_adusta"] {
            check_id(&mut c, "id", good);
        }
        assert!(c.problems.is_empty(), "{:?}", c.problems);
        for bad in ["", "a b", ".hidden", "a/b", "é"] {
            check_id(&mut c, bad, bad);
        }
        assert_eq!(c.problems.len(), 5);
    }
}
