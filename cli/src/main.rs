//! `bodyreshape`: the command-line front end (model build and report; later batch, farm, demo
//! and benchmarks).

mod bench;
mod bench_track;
mod model_cmd;
mod picture;
mod synth_cmd;
mod track_cmd;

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
    /// Track the body in a clip (frames + mattes) and write a track file.
    Track(track_cmd::TrackArgs),
    /// Measure results.
    Eval {
        #[command(subcommand)]
        command: track_cmd::EvalCommand,
    },
    /// Benchmarks that print JSON (see `bench warp --help`).
    #[command(subcommand)]
    Bench(bench::Bench),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model { command } => model_cmd::run(command),
        Command::Synth(args) => synth_cmd::run(args),
        Command::Track(args) => track_cmd::run_track(args),
        Command::Eval { command } => track_cmd::run_eval(command),
        Command::Bench(b) => bench::run(&b),
    };
    if let Err(e) = result {
        eprintln!("bodyreshape: {e}");
        std::process::exit(1);
    }
}
