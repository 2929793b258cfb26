use super::progress_bar;
use anyhow::bail;
use data::capture::Capture;
use data::dataset::{DatasetLayers, DatasetOptions, build_dataset};
use data::registered::RegisteredSequence;
use data::staging::OutputPath;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct DatasetArgs {
    /// The capture folder (`synth` writes one; real captures in the same layout load too).
    #[arg(long)]
    pub capture: PathBuf,
    /// The dataset folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Use the synthetic capture's ground-truth two-layer meshes (CAPTURE/gt).
    #[arg(long, conflicts_with = "registered")]
    pub from_gt: bool,
    /// Registered two-layer meshes (the output of `twolayer register`).
    #[arg(long)]
    pub registered: Option<PathBuf>,
    /// Geometry UV map size (square, texels).
    #[arg(long, default_value_t = 64)]
    pub geometry_size: usize,
    /// Texture size (square, texels).
    #[arg(long, default_value_t = 64)]
    pub texture_size: usize,
    /// Ambient-occlusion map size (square, texels).
    #[arg(long, default_value_t = 32)]
    pub ao_size: usize,
    /// Cameras whose textures are stored, comma separated (default: all).
    #[arg(long, value_delimiter = ',')]
    pub cameras: Option<Vec<String>>,
    /// Keep every n-th camera (applied after --cameras).
    #[arg(long, default_value_t = 1)]
    pub camera_stride: usize,
    /// The single-layer baseline's dataset: one layer, the registration's tracked single-layer
    /// surfaces (`--registered DIR/tracked/`), for `configs/single-layer.toml`.
    #[arg(long, conflicts_with = "from_gt")]
    pub single_layer: bool,
    /// The clothing layer's UV layout: `template` (the registration's clothing UVs, a chart cut
    /// from the body's atlas on about a fifth of the map) or `fill` (that chart stretched to fill
    /// the map, each axis on its own: about 2.5 times the texels for the same map sizes).
    #[arg(long, default_value = "template")]
    pub clothing_uv: data::dataset::ClothingUv,
    /// Fraction of frames (the last ones) held out for validation.
    #[arg(long, default_value_t = 0.2)]
    pub validation_fraction: f32,
    /// Registered frames held out for validation instead, `A..B[:STEP]` (e.g. a motion segment
    /// in the middle of a long capture; the frames on both sides train).
    #[arg(long, conflicts_with = "validation_fraction")]
    pub validation_frames: Option<data::frames::FrameRange>,
    /// Replace --out even when it holds files that are not an earlier output of this command
    /// (never the current folder, the home folder or an input).
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: DatasetArgs) -> anyhow::Result<()> {
    let out = OutputPath::new(&a.out, a.force);
    let inputs = [Some(a.capture.as_path()), a.registered.as_deref()];
    // Refused before the work starts (`build_dataset` checks again when it writes).
    data::staging::check_replaceable(&out, "dataset", &inputs.into_iter().flatten().collect::<Vec<_>>())?;
    let capture = Capture::open(&a.capture)?;
    let (reg_dir, label) = match (&a.registered, a.from_gt) {
        (Some(r), _) => (r.clone(), format!("registration {}", r.display())),
        (None, true) => (a.capture.join("gt"), "ground truth".to_string()),
        (None, false) => bail!("say where the two-layer meshes come from: --registered DIR or --from-gt"),
    };
    let seq = RegisteredSequence::open(&reg_dir)?;
    if a.camera_stride == 0 {
        bail!("--camera-stride must be ≥ 1");
    }
    let names = a.cameras.clone().unwrap_or_else(|| capture.meta.cameras.clone());
    let cameras: Vec<String> = names.into_iter().step_by(a.camera_stride).collect();
    let opts = DatasetOptions {
        geometry_size: a.geometry_size,
        texture_size: a.texture_size,
        ao_size: a.ao_size,
        cameras: Some(cameras),
        validation_fraction: a.validation_fraction,
        validation_frames: a.validation_frames,
        layers: if a.single_layer { DatasetLayers::Single } else { DatasetLayers::Two },
        clothing_uv: a.clothing_uv,
        ..DatasetOptions::default()
    };
    let start = std::time::Instant::now();
    let bar = progress_bar(capture.meta.num_frames as u64, "dataset");
    let m = build_dataset(&capture, &seq, &label, &opts, out, &|done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    crate::say!(
        "dataset: {} frames ({} train / {} validation) × {} cameras, geometry {}², texture {}², AO {}², pose {} / face {} values, {:.1} MB, {:.1} s ({:.2} s/frame) → {}",
        m.frames.len(),
        m.train_frames.len(),
        m.validation_frames.len(),
        m.cameras.len(),
        m.geometry_size,
        m.texture_size,
        m.ao_size,
        m.pose_dim,
        m.face_dim,
        data::synth::dir_size(&a.out) as f64 / 1e6,
        secs,
        secs / m.frames.len().max(1) as f64,
        a.out.display()
    );
    for (name, layer) in &m.layers {
        if let Some(f) = layer.geometry_floor_mm {
            crate::say!(
                "  {name}: the {}² geometry map holds the vertices to {:.2} mm (mean; RMS {:.2}) — no decoder does better",
                m.geometry_size,
                f.mean,
                f.rms
            );
        }
    }
    super::report(&m)?;
    Ok(())
}
