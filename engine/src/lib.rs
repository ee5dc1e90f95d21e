//! The engine of quama-dose, in three parts whose folders show the architecture:
//!
//! - [`language`]: the recipe language, from file to plan. The span-keeping YAML reader
//!   ([`language::yaml`]), recipes and units ([`language::recipe`]), material and container
//!   profiles ([`language::profile`]), station files ([`language::station_file`]), the
//!   [`Plan`] they resolve into ([`language::plan`]), `validate` over folders
//!   ([`language::validate`]) and located diagnostics ([`language::diagnostic`]).
//! - [`run`]: executing a plan. Controllers ([`run::control`]), one pour phase by phase
//!   ([`run::executor`]), the safety monitor ([`run::safety`]), the run loop over a plan
//!   ([`run::run_loop`]), the built-in simulated station ([`run::sim_station`]) and trials for
//!   evaluation ([`run::eval`]).
//! - [`records`]: what a run leaves behind. The hash-chained audit trail ([`records::audit`])
//!   and the observer that writes it ([`records::run_audit`]), the HTML report
//!   ([`records::report`]), the paper's metrics ([`records::metrics`]) and demonstrations
//!   ([`records::demo_record`]).
//!
//! Dependencies point one way: `records` and `run` use `language`; `language` uses neither.
//! The engine knows nothing of TCP, serial or CAN: a station is only the `quama-station`
//! traits, and the built-in one is `quama-sim`.

#![forbid(unsafe_code)]

pub mod language;
pub mod records;
pub mod run;

pub use language::diagnostic::{Diagnostic, Diagnostics};
pub use language::plan::{load_plan, Plan, PlanStep, PourStep};
pub use language::profile::{ContainerProfile, MaterialKind, MaterialProfile, ProfileLibrary};
pub use language::station_file::StationFile;
