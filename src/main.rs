//! `twolayer`: the command line, the table of its subcommands; each one is a function of the `commands` crate.

use commands as cmd;
mod malloc;

use clap::{CommandFactory, Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "twolayer", version, about = "Two-layer (body + clothing) codec avatars. Units: millimetres.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// No progress bars or progress lines (on a terminal: bars; otherwise a line every 10 s).
    #[arg(long, global = true)]
    quiet: bool,
    /// Print the command's summary as one JSON object on stdout (prose and progress on stderr).
    #[arg(long, global = true)]
    json: bool,
    /// Compute device: flex (CPU), wgpu (a GPU, or Mesa's lavapipe; cargo feature `wgpu`),
    /// ndarray (cargo feature `ndarray`).
    #[arg(long, global = true, env = "TWOLAYER_DEVICE", default_value = "flex",
          value_parser = cmd::choices::<train::run::backend::Backend>(&train::run::backend::NAMES))]
    device: train::run::backend::Backend,
}

#[derive(Subcommand)]
enum Command {
    /// Pose the body with a BVH clip: one OBJ per frame (mm) and the joint positions as JSON.
    Pose(cmd::pose::PoseArgs),
    /// Print the body model: vertices, faces, joints, pose dimension, height.
    Info(cmd::info::InfoArgs),
    /// Make a synthetic multi-view capture (with ground truth) from the real assets.
    Synth(cmd::synth::SynthArgs),
    /// Register two-layer meshes (inner body + upper clothing) per frame from a capture (supplementary §1).
    Register(cmd::register::RegisterArgs),
    /// Join the shards of a sharded command (register, align, render, ablate-window, compare), or parts of a capture registered with --templates.
    Merge(cmd::register::MergeArgs),
    /// Build the two-layer UV dataset from a capture and its registered (or ground-truth) meshes.
    Dataset(cmd::dataset::DatasetArgs),
    /// Write PNGs of every map of one dataset frame.
    Show(cmd::show::ShowArgs),
    /// Train the body network and clothing VAE together — or the single-layer baseline (checkpoints, exact resume).
    Train(cmd::fit::TrainArgs),
    /// Write the loss curves of a run as PNG.
    Plot(cmd::fit::PlotArgs),
    /// Evaluate a trained run on the held-out frames.
    Eval(cmd::avatar::EvalArgs),
    /// Train the temporal CNN (pose window → clothing latent, or the single layer's) of a trained run.
    TrainTcn(cmd::avatar::TrainTcnArgs),
    /// The temporal-window ablation: one temporal CNN per window, scored on held-out frames.
    AblateWindow(cmd::avatar::AblateArgs),
    /// The two-layer avatar against the single-layer baseline on held-out frames, driven by pose, vs the ground truth.
    Compare(cmd::avatar::CompareArgs),
    /// Drive the avatar by pose only and write both layers per frame.
    Animate(cmd::avatar::AnimateArgs),
    /// Drive the avatar live: poses (BVH or stdin lines) → temporal CNN → decoders → LBS → one camera's render, per frame, timed.
    Drive(cmd::drive::DriveArgs),
    /// The pose-driven avatar as one glTF 2.0 binary (body and clothing nodes, animated), and per-frame OBJ.
    Export(cmd::export::ExportArgs),
    /// Write `model.safetensors` (the weights for Python, PyTorch and other tools) into a run's checkpoints that lack it.
    ExportWeights(cmd::weights::ExportWeightsArgs),
    /// Decode one dataset sample with a run's avatar and write its inputs and maps as safetensors.
    Decode(cmd::weights::DecodeArgs),
    /// Write a self-contained HTML page (three.js) that plays an exported avatar; optionally serve it.
    View(cmd::export::ViewArgs),
    /// Render the trained avatar's textured layers into the capture's cameras; PSNR / SSIM against the photos.
    Render(cmd::render::RenderArgs),
    /// Lay out views (rows) × panels of `render` folders (columns) as one PNG.
    ContactSheet(cmd::render::ContactSheetArgs),
    /// Fine-tune the trained avatar through the renderer on the captured photos (Eq. 3) into RUN/inverse.
    InverseRender(cmd::inverse::InverseRenderArgs),
    /// Photometric texture alignment (§5.4): per temporal chunk, inverse rendering of the anchor; writes an aligned registered sequence.
    Align(cmd::inverse::AlignArgs),
    /// Slide a registered clothing layer along its surface until every frame's unwrapped photos agree with one texture.
    Slide(cmd::inverse::SlideArgs),
    /// Score a registered sequence's clothing against a synthetic capture's ground truth (correspondence error, texture drift).
    Drift(cmd::inverse::DriftArgs),
    /// Time the two-layer training step of a config on random data of its real sizes (ms per step, peak memory).
    BenchStep(cmd::bench::BenchStepArgs),
    /// Mutation-fuzz every file reader from real seed files (panics, hangs and memory are findings).
    Fuzz(cmd::fuzz::FuzzArgs),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell) on stdout.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// The whole pipeline on the embedded defaults: synth → register → dataset → train → train-tcn → eval → animate → export → render.
    Demo(cmd::demo::DemoArgs),
}

fn main() -> ExitCode {
    malloc::tune();
    let cli = Cli::parse();
    cmd::progress::set_quiet(cli.quiet);
    cmd::output::set(cli.json, cli.device);
    let result = match cli.command {
        Command::Pose(a) => cmd::pose::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::Synth(a) => cmd::synth::run(a),
        Command::Register(a) => cmd::register::run(a),
        Command::Merge(a) => cmd::register::merge(a),
        Command::Dataset(a) => cmd::dataset::run(a),
        Command::Show(a) => cmd::show::run(a),
        Command::Train(a) => cmd::fit::run(a),
        Command::Plot(a) => cmd::fit::plot(a),
        Command::Eval(a) => cmd::avatar::eval(a),
        Command::TrainTcn(a) => cmd::avatar::train_tcn(a),
        Command::AblateWindow(a) => cmd::avatar::ablate(a),
        Command::Compare(a) => cmd::avatar::compare(a),
        Command::Animate(a) => cmd::avatar::animate(a),
        Command::Drive(a) => cmd::drive::run(a),
        Command::Export(a) => cmd::export::export(a),
        Command::View(a) => cmd::export::view(a),
        Command::ExportWeights(a) => cmd::weights::export_weights(a),
        Command::Decode(a) => cmd::weights::decode(a),
        Command::Render(a) => cmd::render::run(a).map(|_| ()),
        Command::ContactSheet(a) => cmd::render::contact_sheet(a),
        Command::InverseRender(a) => cmd::inverse::inverse_render(a),
        Command::Align(a) => cmd::inverse::align(a).map(|_| ()),
        Command::Drift(a) => cmd::inverse::drift(a),
        Command::Slide(a) => cmd::inverse::slide(a),
        Command::BenchStep(a) => cmd::bench::run(a),
        Command::Fuzz(a) => cmd::fuzz::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "twolayer", &mut std::io::stdout());
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--help` explains every option of every command (hidden test-only flags aside).
    #[test]
    fn every_argument_has_a_help_line() {
        let cli = Cli::command();
        let mut missing = Vec::new();
        let mut check = |command: &clap::Command, prefix: &str| {
            for arg in
                command.get_arguments().filter(|a| !a.is_hide_set() && a.get_id() != "help" && a.get_id() != "version")
            {
                if arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{prefix}{} {}", command.get_name(), arg.get_id()));
                }
            }
        };
        check(&cli, "");
        for sub in cli.get_subcommands() {
            check(sub, "twolayer ");
        }
        assert!(missing.is_empty(), "arguments without a help line: {missing:?}");
    }

    /// The choice-valued options list their values (`--help`, shell completions).
    #[test]
    fn choices_list_their_values() {
        let cli = Cli::command();
        let values = |command: &clap::Command, id: &str| -> Vec<String> {
            let arg = command.get_arguments().find(|a| a.get_id() == id).unwrap_or_else(|| panic!("no --{id}"));
            arg.get_possible_values().iter().map(|v| v.get_name().to_string()).collect()
        };
        assert_eq!(values(&cli, "device"), ["flex", "wgpu", "ndarray"]);
        let sub = |name: &str| cli.find_subcommand(name).unwrap();
        assert_eq!(values(sub("render"), "driver"), ["encoder", "tcn"]);
        assert_eq!(values(sub("export"), "driver"), ["encoder", "tcn"]);
        assert_eq!(values(sub("train-tcn"), "loss"), ["latent", "geometry"]);
        assert_eq!(values(sub("bench-step"), "conv"), ["fused", "fused-gemm", "im2col", "native"]);
    }
}
