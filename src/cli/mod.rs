//! The command line: argument definitions (clap derive) and one file per subcommand. Commands
//! call the library and turn its errors into one-line messages (`anyhow` lives here, at the
//! edge); no pipeline logic lives in this module.

mod info;
mod reconstruct;
mod synth;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// TopoGS Studio: reconstruct a connected planar model (planes, edges, corners) of an indoor
/// scene from posed photos.
///
/// DATASET arguments take a folder (nerfstudio transforms.json or COLMAP sparse/0, with optional
/// depth/, normals/ and masks/ priors) or the word `demo` for the built-in demo room.
#[derive(Parser, Debug)]
#[command(name = "topogs", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    Synth(synth::SynthArgs),
    Info(info::InfoArgs),
    Reconstruct(reconstruct::ReconstructArgs),
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Synth(a) => synth::run(a),
        Command::Info(a) => info::run(a),
        Command::Reconstruct(a) => reconstruct::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the chain of causes joined, as the user needs to see which file failed.
            eprintln!("error: {}", chain(&e));
            ExitCode::FAILURE
        }
    }
}

fn chain(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if !parts.iter().any(|p| p.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}
