//! `quama-dose completions SHELL`.

use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The shell to write a completion script for.
    shell: clap_complete::Shell,
}

pub fn run(args: Args, command: &mut clap::Command) -> anyhow::Result<ExitCode> {
    let name = command.get_name().to_string();
    clap_complete::generate(args.shell, command, name, &mut std::io::stdout());
    Ok(ExitCode::SUCCESS)
}
