//! The `bodyreshape` command.

mod bench;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "bodyreshape", about = "Body Reshape tools")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Benchmarks (see `bench warp --help`).
    #[command(subcommand)]
    Bench(bench::Bench),
}

fn main() {
    let result = match Cli::parse().cmd {
        Cmd::Bench(b) => bench::run(&b),
    };
    if let Err(e) = result {
        eprintln!("bodyreshape: {e}");
        std::process::exit(1);
    }
}
