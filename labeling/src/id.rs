//! Identifiers that become file and folder names: campaign, trial, species and plate ids, and
//! dataset names. One grammar, checked where an identifier enters (a campaign file, a
//! recording's metadata, a topic map, the command line), so that no id can name a path outside
//! the folder it is meant for:
//!
//! - 1 to [`MAX_ID_LEN`] characters;
//! - ASCII letters, digits, `-`, `_` and `.` only (no `/`, `\`, spaces or other characters);
//! - the first a letter, a digit or `_` (so no hidden file, no `.` or `..`, nothing a shell or
//!   a command line takes for an option).

/// The longest identifier (characters), so that a recording's name with its suffixes
/// (`.a12.mcap.part`) stays far inside every file system's name limit.
pub const MAX_ID_LEN: usize = 80;

/// Why a string is not an identifier.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum IdError {
    /// Nothing at all.
    #[error("an id must not be empty")]
    Empty,
    /// Longer than [`MAX_ID_LEN`].
    #[error("`{id}` is {len} characters long; an id has at most {MAX_ID_LEN}")]
    TooLong {
        /// The id (cut to the limit).
        id: String,
        /// Its length in characters.
        len: usize,
    },
    /// A campaign id longer than [`MAX_CAMPAIGN_LEN`], which its trial ids would not fit.
    #[error(
        "a campaign id is {len} characters long; it has at most {MAX_CAMPAIGN_LEN}, so that its \
         trial ids (`CAMPAIGN.d01-s02`) stay within {MAX_ID_LEN}"
    )]
    TooLongCampaign {
        /// Its length in characters.
        len: usize,
    },
    /// A character outside the alphabet, or `.` / `-` first.
    #[error(
        "`{id}` may hold only ASCII letters, digits, `-`, `_` and `.` (not `.` or `-` first): \
         it names files and folders"
    )]
    Invalid {
        /// The id as given.
        id: String,
    },
}

/// The longest campaign id: a trial id is the campaign's id, `.` and the slot (`d01-s02`,
/// [`trial_id`]), and must stay within [`MAX_ID_LEN`].
pub const MAX_CAMPAIGN_LEN: usize = 64;

/// A trial's id, unique across campaigns: the campaign's id, `.`, and the trial's slot in the
/// campaign (`spring-2026.d01-s02`). Recordings carry it as `scensory.trial.trial_id`.
pub fn trial_id(campaign: &str, slot: &str) -> String {
    format!("{campaign}.{slot}")
}

/// Checks a campaign id: the id grammar, and at most [`MAX_CAMPAIGN_LEN`] characters.
pub fn check_campaign_id(id: &str) -> Result<(), IdError> {
    check_id(id)?;
    let len = id.chars().count();
    if len > MAX_CAMPAIGN_LEN {
        return Err(IdError::TooLongCampaign { len });
    }
    Ok(())
}

/// Checks `id` against the grammar of this module.
pub fn check_id(id: &str) -> Result<(), IdError> {
    let len = id.chars().count();
    if len == 0 {
        return Err(IdError::Empty);
    }
    if len > MAX_ID_LEN {
        return Err(IdError::TooLong {
            id: id.chars().take(MAX_ID_LEN).collect(),
            len,
        });
    }
    let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
    let first_ok = id
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphanumeric() || c == '_');
    if first_ok && id.chars().all(allowed) {
        Ok(())
    } else {
        Err(IdError::Invalid { id: id.to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grammar_by_hand() {
        for good in [
            "p513",
            "d01-s02",
            "plate-513.a",
            "B_adusta",
            "_x",
            "9",
            "a..b",
        ] {
            assert_eq!(check_id(good), Ok(()), "{good}");
        }
        for bad in [
            "a/b",
            "a\\b",
            "../escape",
            "..",
            ".",
            ".hidden",
            "-flag",
            "a b",
            "é",
            "/abs",
            "a/../../outside/X",
            "tab\t",
        ] {
            assert!(
                matches!(check_id(bad), Err(IdError::Invalid { .. })),
                "{bad}"
            );
        }
        assert_eq!(check_id(""), Err(IdError::Empty));
        let long = "x".repeat(MAX_ID_LEN + 1);
        assert!(matches!(
            check_id(&long),
            Err(IdError::TooLong { len, .. }) if len == MAX_ID_LEN + 1
        ));
        assert_eq!(check_id(&"x".repeat(MAX_ID_LEN)), Ok(()));
    }

    #[test]
    fn a_trial_id_joins_campaign_and_slot_within_the_limit() {
        assert_eq!(trial_id("spring-2026", "d01-s02"), "spring-2026.d01-s02");
        let longest = "c".repeat(MAX_CAMPAIGN_LEN);
        assert_eq!(check_campaign_id(&longest), Ok(()));
        assert_eq!(check_id(&trial_id(&longest, "d999-s999")), Ok(()));
        assert_eq!(
            check_campaign_id(&format!("{longest}c")),
            Err(IdError::TooLongCampaign {
                len: MAX_CAMPAIGN_LEN + 1
            })
        );
        assert!(matches!(
            check_campaign_id("a/b"),
            Err(IdError::Invalid { .. })
        ));
    }
}
