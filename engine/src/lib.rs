//! The engine of quama-dose: recipe language, profile library, validation, controllers, the
//! run loop and the audit trail. Knows nothing of TCP, serial or CAN: a station is only the
//! `quama_station` traits.
//!
//! Recipe side, from file to plan:
//!
//! - [`validate::yaml`] reads YAML into a span-keeping tree; [`validate::de`] reads typed
//!   values from it with located errors; [`diagnostic`] renders those errors.
//! - [`recipe`] is the recipe language; [`profile`] the material and container profiles and
//!   the [`ProfileLibrary`]; [`station_file`] the station description.
//! - [`plan`] resolves a recipe against both into a [`Plan`] ([`load_plan`]); [`validate`]
//!   checks whole folders of files for `quama-dose validate`.
//!
//! Run side:
//!
//! - [`control`]: the [`control::Controller`] trait and the PD baseline.
//! - [`executor`]: runs one pour on a station, phase by phase, at the control rate.
//! - [`metrics`]: MAE, Success@1g, overshoot and undershoot as the paper defines them.
//! - [`safety`]: the safety monitor that aborts a pour on a faulty scale or a runaway step.
//! - [`audit`]: the hash-chained audit trail, its trace sidecar, verification and recovery;
//!   [`report`]: the self-contained HTML report of a run.

pub mod audit;
pub mod control;
pub mod demo_record;
pub mod diagnostic;
pub mod eval;
pub mod executor;
pub mod metrics;
pub mod plan;
pub mod profile;
pub mod recipe;
pub mod report;
pub mod run;
pub mod run_audit;
pub mod safety;
pub mod sim_station;
pub mod station;
pub mod station_file;
pub mod validate;

pub use diagnostic::{Diagnostic, Diagnostics};
pub use plan::{load_plan, Plan, PlanStep, PourStep};
pub use profile::{ContainerProfile, MaterialKind, MaterialProfile, ProfileLibrary};
pub use station_file::StationFile;
