//! `bodyreshape`: the command-line front end — model build and report, synthetic footage,
//! tracking, reshaping, evaluation, the demo and benchmarks.

mod bench;
mod bench_track;
mod demo_cmd;
mod frames;
mod model_cmd;
mod picture;
mod progress;
mod reshape_cmd;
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
    /// Smooth a track's poses over time (zero-phase local quadratic fit; pinned frames are
    /// held) without re-tracking.
    Smooth(track_cmd::SmoothArgs),
    /// Warp a frame sequence so the tracked body takes an edited shape (batch Body Reshape).
    Reshape(reshape_cmd::ReshapeArgs),
    /// The whole pipeline on the embedded default: synthetic clip → track → reshape with three
    /// presets → pictures, summary and the OFX bundle.
    Demo(demo_cmd::DemoArgs),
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
        Command::Smooth(args) => track_cmd::run_smooth(args),
        Command::Reshape(args) => reshape_cmd::run(args),
        Command::Demo(args) => demo_cmd::run(args),
        Command::Eval { command } => track_cmd::run_eval(command),
        Command::Bench(b) => bench::run(&b),
    };
    if let Err(e) = result {
        eprintln!("bodyreshape: {e}");
        std::process::exit(1);
    }
}
