//! The dataset build (DESIGN section 7): recordings -> aligned, preprocessed, labelled windows.
//! So far the signal preprocessing: the filters ([`preprocess`]) and one trial's arrays on the
//! grid with their baseline, source pose and phase ([`trial`]). The Parquet tables, splits and
//! the versioned store follow.

pub mod preprocess;
pub mod trial;
