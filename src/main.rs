//! `twolayer`: the command line. Each subcommand is a thin wrapper over the library crates.

mod cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "twolayer", version, about = "Two-layer (body + clothing) codec avatars. Units: millimetres.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Pose the body with a BVH clip: one OBJ per frame (mm) and the joint positions as JSON.
    Pose(cmd::pose::PoseArgs),
    /// Print the body model: vertices, faces, joints, pose dimension, height.
    Info(cmd::info::InfoArgs),
    /// Make a synthetic multi-view capture (with ground truth) from the real assets.
    Synth(cmd::synth::SynthArgs),
    /// Build the two-layer UV dataset from a capture and its registered (or ground-truth) meshes.
    Dataset(cmd::dataset::DatasetArgs),
    /// Write PNGs of every map of one dataset frame.
    Show(cmd::show::ShowArgs),
    /// Train the body network and clothing VAE together (checkpoints, exact resume).
    Train(cmd::train::TrainArgs),
    /// Write the loss curves of a run as PNG.
    Plot(cmd::train::PlotArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Pose(a) => cmd::pose::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::Synth(a) => cmd::synth::run(a),
        Command::Dataset(a) => cmd::dataset::run(a),
        Command::Show(a) => cmd::show::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Plot(a) => cmd::train::plot(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
