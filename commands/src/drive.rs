//! `twolayer drive`: a thin wrapper over `train::drive::stream`.

use std::path::PathBuf;
use train::drive::stream::{DriveOptions, FrameSink, PoseSource};

#[derive(clap::Args)]
pub struct DriveArgs {
    /// The trained run, with its temporal CNN of the window.
    #[arg(long)]
    pub run: PathBuf,
    #[command(flatten)]
    pub clip: super::ClipArgs,
    /// Read poses from stdin instead of --bvh, one frame per line: the root's displacement (mm),
    /// then each joint's axis-angle (radians) in rig order — 3 + 3 × joints numbers (96 for the
    /// cmu_mb rig).
    #[arg(long, conflicts_with_all = ["bvh", "frames"])]
    pub stdin: bool,
    /// Frames per turn of the orbiting camera (default: the clip's length, 120 with --stdin; 0: fixed).
    #[arg(long)]
    pub orbit_frames: Option<usize>,
    /// Rays per vertex of the shadow's ambient occlusion (default: the dataset's 24); fewer are
    /// faster and approximate the occlusion the avatar was trained with (BENCHMARKS.md).
    #[arg(long)]
    pub ao_rays: Option<usize>,
    /// Write raw RGB frames (width × height × 3 bytes each) to stdout, e.g. for
    /// `ffmpeg -f rawvideo -pix_fmt rgb24 -s 256x256 -i -`.
    #[arg(long, conflicts_with = "out")]
    pub raw: bool,
    /// Write frame_%05d.png into this folder (without --raw or --out: frames are timed, not kept).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into --out even when it holds files that are not an earlier output of this command.
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: DriveArgs) -> anyhow::Result<()> {
    let device = super::device()?;
    let source =
        if a.stdin { PoseSource::Lines(Box::new(std::io::stdin().lock())) } else { PoseSource::Bvh(a.clip.drive()) };
    let sink = match (&a.out, a.raw) {
        (Some(out), _) => {
            data::staging::claim_folder(&data::staging::OutputPath::new(out, a.force), "drive", &[&a.run])?;
            FrameSink::Pngs(out.clone())
        }
        (None, true) if super::output::json() => {
            anyhow::bail!(
                "--raw writes the frames to stdout, where --json would write the summary: use --out DIR or leave out --json"
            )
        }
        (None, true) => FrameSink::Raw(Box::new(std::io::BufWriter::new(std::io::stdout().lock()))),
        (None, false) => FrameSink::Discard,
    };
    let opts = DriveOptions { window: a.clip.window, orbit_frames: a.orbit_frames, ao_rays: a.ao_rays };
    let report = train::drive::stream::drive(&a.run, source, sink, &opts, &device)?;
    // The summary goes to stderr: stdout may carry the frames.
    eprint!("{}", report.summary());
    super::report(&report)?;
    Ok(())
}
