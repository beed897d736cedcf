//! Campaigns (DESIGN section 5): one TOML file that names species and their plates, a multi-day
//! schedule, a trial template (waypoint generator, dwell range, move timing), purge and
//! baseline-gate rules and the operator's prompts, plus the rig file it points to.
//!
//! - [`Campaign::load`] (`file`) parses and validates the file and its rig; every problem is
//!   reported at once, each naming its field path. Each section's raw table, typed form and
//!   checks live together: `species`, `schedule` (days, slots, pins), `trial` (generator,
//!   dwells, move timing), `rules` (purge, baseline gate), `operator` (prompts); `checks` holds
//!   what they share.
//! - `order` orders species within and across days (Williams squares, rotating blocks or
//!   seeded shuffles) so day drift and time of day cannot stand in for the label; `slots` gives
//!   every slot its species and plate.
//! - [`plan()`] expands the campaign into concrete, seeded trials and checks every waypoint and
//!   every leg with the arm planner; the same file gives byte-identical plans.
//!
//! The modules depend one way: `checks`, `date`, `cells`; the sections; `order`, `slots`; `file`;
//! `fill` (planning from a dataset version); `plan`.
//!
//! This module runs nothing: the run engine executes a [`CampaignPlan`], and the CLI renders it.
//!
//! ```no_run
//! use scensory_collector::campaign::{Campaign, plan};
//! let campaign = Campaign::load("examples/campaign-sim.toml".as_ref())?;
//! let planned = plan(&campaign)?;
//! for t in &planned.trials {
//!     let s = &t.slot;
//!     println!("{} {} {}: {}", s.id, s.species, s.sample, campaign.operator.load_text(s));
//! }
//! # Ok::<(), scensory_collector::CollectorError>(())
//! ```

mod cells;
mod checks;
mod date;
mod file;
mod fill;
mod operator;
mod order;
mod plan;
mod rules;
mod schedule;
mod slots;
mod species;
mod trial;

pub use cells::ArrayCells;
pub use date::{Date, TimeOfDay, Zone};
pub use file::Campaign;
pub use fill::{FillBalance, Filled, Holdings, WindowCells};
pub use operator::{OperatorSpec, PLACEHOLDERS};
pub use plan::{
    Balance, CampaignPlan, CellCounts, CoverageBalance, DayPlan, Estimate, PlannedTrial, plan,
    plan_fill,
};
pub use rules::{
    Bounds, DRIFT_BUDGET, GateRules, OnTimeout, PurgeMode, PurgeRules, ReferencePolicy,
};
pub use schedule::{Order, Schedule, TrialOverride};
pub use slots::TrialSlot;
pub use species::{SampleSpec, SpeciesSpec, unsimulated};
pub use trial::{Generator, ListPoint, TrialTemplate};
