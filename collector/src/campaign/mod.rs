//! Campaigns (DESIGN section 5): one TOML file that names species and their plates, a multi-day
//! schedule, a trial template (waypoint generator, dwell range, move timing), purge and
//! baseline-gate rules and the operator's prompts, plus the rig file it points to.
//!
//! - [`Campaign::load`] parses and validates the file and its rig; every problem is reported
//!   at once, each naming its field path.
//! - [`schedule`] orders species within and across days (Williams squares, rotating blocks or
//!   seeded shuffles) so day drift and time of day cannot stand in for the label.
//! - [`plan()`] expands the campaign into concrete, seeded trials and checks every waypoint and
//!   every leg with the arm planner; the same file gives byte-identical plans.
//!
//! This module runs nothing: the run engine executes a [`CampaignPlan`], and the CLI renders it.
//!
//! ```no_run
//! use scensory_collector::campaign::{Campaign, plan};
//! let campaign = Campaign::load("examples/campaign-sim.toml".as_ref())?;
//! let planned = plan(&campaign)?;
//! for t in &planned.trials {
//!     println!("{} {} {}: {}", t.id, t.species, t.sample, campaign.operator.load_text(t));
//! }
//! # Ok::<(), scensory_collector::CollectorError>(())
//! ```

mod config;
mod date;
mod plan;
pub mod schedule;

pub use config::{
    Bounds, Campaign, GateRules, Generator, ListPoint, OnTimeout, OperatorSpec, Order,
    PLACEHOLDERS, PurgeRules, SampleSpec, Schedule, SpeciesSpec, TrialOverride, TrialTemplate,
};
pub use date::{Date, TimeOfDay};
pub use plan::{Balance, CampaignPlan, DayPlan, Estimate, PlannedTrial, TrialSlot, plan};
