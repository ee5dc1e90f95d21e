//! `quama-dose schema`: writes the JSON Schemas of recipes, materials, containers and
//! stations (generated from the engine's types) into a folder, `schemas/` by default.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder to write the schemas into.
    #[arg(long, value_name = "DIR", default_value = "schemas")]
    out: PathBuf,
    /// Write nothing; exit 1 when a file in the folder differs from what would be written.
    #[arg(long)]
    check: bool,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut stale = Vec::new();
    if !args.check {
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
    }
    for (name, text) in quama_engine::language::validate::schema::all_schemas() {
        let path = args.out.join(name);
        if args.check {
            if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
                stale.push(path);
            }
        } else {
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
            println!("wrote {}", path.display());
        }
    }
    if stale.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        for p in &stale {
            eprintln!("stale: {} (run `quama-dose schema`)", p.display());
        }
        Ok(ExitCode::from(1))
    }
}
