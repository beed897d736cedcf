//! Baselines that are not burn modules: the random forest on static features. (The static-feature
//! MLP is a burn module, in `models::mlp`; the Drosophila-inspired pipeline is a later phase.)

pub mod rf;
