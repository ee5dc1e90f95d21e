//! One module per subcommand: each turns parsed arguments into a call of the library crates
//! and an exit code.

pub mod audit;
pub mod completions;
pub mod demos;
pub mod eval;
pub mod experiments;
pub mod numbers;
pub mod report;
pub mod run;
pub mod schema;
pub mod sim_balance;
pub mod sim_xarm;
pub mod train;
pub mod validate;
