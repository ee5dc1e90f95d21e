//! Executing a plan on a station: controllers, one pour phase by phase, the safety monitor,
//! the run loop, the built-in simulated station and evaluation trials.

pub mod control;
pub mod eval;
pub mod executor;
pub mod experiments;
pub mod paced;
pub mod run_loop;
pub mod safety;
pub mod session;
pub mod sim_station;
pub mod station;
pub mod stop;
