//! One module per subcommand: each turns parsed arguments into a call of the library crates
//! and an exit code.

pub mod completions;
pub mod sim_xarm;
