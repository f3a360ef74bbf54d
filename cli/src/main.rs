//! `bodyreshape`: the command-line front end (model build and report; later batch, farm, demo
//! and benchmarks).

mod model_cmd;
mod picture;
mod synth_cmd;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "bodyreshape",
    version,
    about = "Body Reshape: track and reshape people in video"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build or inspect the morphable body model.
    Model {
        #[command(subcommand)]
        command: model_cmd::ModelCommand,
    },
    /// Render synthetic footage with exact ground truth (frames, mattes, truth.track).
    Synth(synth_cmd::SynthArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model { command } => model_cmd::run(command),
        Command::Synth(args) => synth_cmd::run(args),
    };
    if let Err(e) = result {
        eprintln!("bodyreshape: {e}");
        std::process::exit(1);
    }
}
