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
}
