//! `quama-dose validate PATH...`: checks recipe, profile and station files and reports every
//! problem. Exit status 0 when all files are valid, 1 when some file is invalid, 2 for a
//! usage or I/O error (a missing path, an unreadable file, a broken --station or --profiles).

use std::path::PathBuf;
use std::process::ExitCode;

use quama_engine::language::diagnostic::Diagnostics;
use quama_engine::language::validate::{validate_paths, ValidateContext, ValidationReport};
use quama_engine::{ProfileLibrary, StationFile};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// rustc-style messages with the line and a caret.
    Human,
    /// One JSON document with every diagnostic.
    Json,
    /// GitHub Actions annotations (`::error file=...,line=...,col=...::`).
    Github,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Files and folders to check (folders recursively: *.yaml, *.yml).
    #[arg(required = true)]
    paths: Vec<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Human)]
    format: Format,
    /// A directory of extra material and container profiles.
    #[arg(long, value_name = "DIR")]
    profiles: Option<PathBuf>,
    /// Also bind each recipe to this station (slots, vessel, balance, what is loaded where);
    /// without it a recipe is judged on its own and passes if it is right for some station.
    #[arg(long, value_name = "FILE")]
    station: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let (library, station) = match context(&args) {
        Ok(c) => c,
        Err(d) => {
            eprint!("{d}");
            eprintln!("error: the profiles or the station could not be loaded");
            return Ok(ExitCode::from(2));
        }
    };
    let ctx = ValidateContext { library: &library, station: station.as_ref() };
    let report = match validate_paths(&args.paths, &ctx) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    if report.files.is_empty() {
        eprintln!("error: no *.yaml or *.yml files under the given paths");
        return Ok(ExitCode::from(2));
    }
    crate::output::print(&render(&report, args.format))?;
    Ok(ExitCode::from(report.exit_code()))
}

fn context(args: &Args) -> Result<(ProfileLibrary, Option<StationFile>), Diagnostics> {
    let mut library = ProfileLibrary::builtin()?;
    if let Some(dir) = &args.profiles {
        library = library.with_dir(dir)?;
    }
    match &args.station {
        Some(path) => StationFile::load_with_library(path, library).map(|(s, l)| (l, Some(s))),
        None => Ok((library, None)),
    }
}

/// The report in the chosen format.
pub fn render(report: &ValidationReport, format: Format) -> String {
    let files = report.files.len();
    let invalid = report.invalid_files();
    let problems = report.diagnostics().count();
    let plural = |n: usize, word: &str| format!("{n} {word}{}", if n == 1 { "" } else { "s" });
    let summary = format!(
        "{} checked, {invalid} invalid, {}",
        plural(files, "file"),
        plural(problems, "problem")
    );
    match format {
        Format::Human => {
            let mut out = String::new();
            for d in report.diagnostics() {
                out += &d.render_human();
                out.push('\n');
            }
            out + &summary + "\n"
        }
        Format::Github => {
            let mut out = String::new();
            for d in report.diagnostics() {
                out += &d.render_github();
                out.push('\n');
            }
            out + &summary + "\n"
        }
        Format::Json => {
            let diagnostics: Vec<serde_json::Value> =
                report.diagnostics().map(|d| d.to_json()).collect();
            let doc = serde_json::json!({
                "files": files,
                "invalid_files": invalid,
                "diagnostics": diagnostics,
            });
            serde_json::to_string_pretty(&doc).unwrap_or_default() + "\n"
        }
    }
}
