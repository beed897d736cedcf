//! The dataset build (DESIGN section 7): recordings -> aligned, preprocessed, labelled windows.
//! So far: the filters ([`preprocess`]), one trial's arrays on the grid with their baseline,
//! source pose and phase ([`trial`]), and the labelled, filtered single-array windows
//! ([`windows`]). The Parquet tables, splits and the versioned store follow.

pub mod preprocess;
pub mod trial;
pub mod windows;
