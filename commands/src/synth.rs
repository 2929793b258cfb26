use super::progress_bar;
use data::staging::OutputPath;
use data::synth::config::SynthConfig;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Synthetic capture settings (TOML; every key written or inherited, e.g. `extends = "synth.toml"`)
    #[arg(long, default_value = "configs/synth.toml")]
    pub config: PathBuf,
    /// The capture folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// BVH clip (default: the committed CMU 01_01).
    #[arg(long)]
    pub bvh: Option<PathBuf>,
    /// Frames of the clip resampled to the capture rate, `A..B[:STEP]`.
    #[arg(long)]
    pub frames: Option<data::frames::FrameRange>,
    /// Number of cameras: split evenly over the configured rings.
    #[arg(long)]
    pub cameras: Option<usize>,
    /// Image size `WxH`.
    #[arg(long, value_parser = parse_resolution)]
    pub resolution: Option<(u32, u32)>,
    /// Replace --out even when it holds files that are not an earlier output of this command
    /// (never the current folder, the home folder or an input).
    #[arg(long)]
    pub force: bool,
}

fn parse_resolution(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("resolution must look like 256x256, got '{s}'");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?))
}

pub fn run(a: SynthArgs) -> anyhow::Result<()> {
    let mut cfg = SynthConfig::from_toml(&super::config_text(&a.config)?, &a.config)?;
    if let Some(b) = a.bvh {
        cfg.motion.bvh = Some(b);
    }
    if let Some(f) = a.frames {
        cfg.motion.frames = f.to_string();
    }
    if let Some(n) = a.cameras {
        let rings = cfg.cameras.rings.len();
        if n == 0 || n % rings != 0 {
            anyhow::bail!(
                "--cameras {n} must be a positive multiple of the {rings} camera rings in {}",
                a.config.display()
            );
        }
        cfg.cameras.per_ring = n / rings;
    }
    if let Some((w, h)) = a.resolution {
        cfg.cameras.width = w;
        cfg.cameras.height = h;
    }
    cfg.validate().map_err(|m| anyhow::anyhow!("{}: {m}", a.config.display()))?;
    let bar = progress_bar(0, "synth");
    let s = data::synth::synthesize(
        &cfg,
        &data::AssetPaths::default(),
        OutputPath::new(&a.out, a.force),
        &|done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )?;
    bar.finish_and_clear();
    crate::say!(
        "capture: {} frames × {} cameras at {}×{}, body {} / garment {} vertices, {:.0} scan points per frame, {:.1} MB, {:.1} s ({:.2} s/frame) → {}",
        s.frames,
        s.cameras,
        s.width,
        s.height,
        s.body_vertices,
        s.garment_vertices,
        s.scan_points_mean,
        s.bytes as f64 / 1e6,
        s.seconds,
        s.seconds / s.frames.max(1) as f64,
        a.out.display()
    );
    super::report(&s)?;
    Ok(())
}
