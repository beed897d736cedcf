//! The range checks the settings tables share, so that a value out of range is refused in one
//! wording wherever it appears, naming its field.

use crate::{PerceptionError, Result};

fn refuse(field: &str, reason: String) -> Result<()> {
    Err(PerceptionError::Config {
        field: field.into(),
        reason,
    })
}

/// A finite number above zero: a length, a width, a time constant.
pub(crate) fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        refuse(field, format!("must be a positive number, got {v}"))
    }
}

/// Above zero, where infinity lifts the limit: a timeout, a travel budget.
pub(crate) fn positive_limit(field: &str, v: f64) -> Result<()> {
    if v > 0.0 {
        Ok(())
    } else {
        refuse(field, format!("must be positive (inf: no limit), got {v}"))
    }
}

/// A finite number, zero or more: a wait, a margin.
pub(crate) fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        refuse(field, format!("must be zero or more, got {v}"))
    }
}

/// Within 0..=1: a threshold, a share, a decay factor.
pub(crate) fn fraction(field: &str, v: f64) -> Result<()> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        refuse(field, format!("must be within 0..=1, got {v}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_check_takes_its_range_and_names_the_field() {
        assert!(positive("a", 0.1).is_ok());
        for v in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = positive("a.b", v).unwrap_err().to_string();
            assert!(e.starts_with("a.b: must be a positive number"), "{e}");
        }
        assert!(positive_limit("a", f64::INFINITY).is_ok());
        assert!(positive_limit("a", 0.0).is_err() && positive_limit("a", f64::NAN).is_err());
        assert!(non_negative("a", 0.0).is_ok());
        assert!(non_negative("a", -0.1).is_err() && non_negative("a", f64::INFINITY).is_err());
        assert!(fraction("a", 0.0).is_ok() && fraction("a", 1.0).is_ok());
        assert!(fraction("a", 1.01).is_err() && fraction("a", f64::NAN).is_err());
    }
}
