//! `twolayer demo`: the main job on the embedded defaults, with small settings; it ends with
//! textured renders of held-out frames (`twolayer render`).

use super::{dataset, synth, train};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct DemoArgs {
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Frames of the 30 fps clip to capture.
    #[arg(long, default_value = "1..151")]
    pub frames: String,
    /// Training iterations (default: configs/small.toml's).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Temporal CNN iterations (default: configs/small.toml's).
    #[arg(long)]
    pub tcn_iterations: Option<usize>,
    /// Train on the capture's ground truth instead of registering the capture first
    /// (`twolayer register`, supplementary §1; about 7 of the demo's 16 minutes).
    #[arg(long)]
    pub from_gt: bool,
}

pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    let start = std::time::Instant::now();
    let (capture, ds, run, anim) =
        (a.out.join("capture"), a.out.join("dataset"), a.out.join("run"), a.out.join("animation"));
    let registered = a.out.join("registered");
    let step = |name: &str| println!("[{:6.1} s] {name}", start.elapsed().as_secs_f64());
    step("synth: synthetic multi-view capture");
    synth::run(synth::SynthArgs {
        config: "configs/synth.toml".into(),
        out: capture.clone(),
        bvh: None,
        frames: Some(a.frames.parse().map_err(anyhow::Error::msg)?),
        cameras: None,
        resolution: None,
    })?;
    let register = !a.from_gt;
    if register {
        step("register: two-layer registration of the capture (configs/register.toml)");
        super::register::run(super::register::RegisterArgs {
            capture: capture.clone(),
            out: registered.clone(),
            frames: None,
            config: "configs/register.toml".into(),
            templates: None,
            body: super::BodyArgs::default(),
        })?;
    }
    step(if register {
        "dataset: two-layer UV dataset from the registration"
    } else {
        "dataset: two-layer UV dataset from the ground truth"
    });
    dataset::run(dataset::DatasetArgs {
        capture: capture.clone(),
        out: ds.clone(),
        from_gt: a.from_gt,
        registered: register.then(|| registered.clone()),
        geometry_size: 64,
        texture_size: 64,
        ao_size: 32,
        cameras: None,
        camera_stride: 3,
        validation_fraction: 0.2,
    })?;
    step("train: body network + clothing VAE (configs/small.toml)");
    if run.exists() {
        std::fs::remove_dir_all(&run)?;
    }
    train::run(train::TrainArgs {
        config: "configs/small.toml".into(),
        data: ds.clone(),
        run: run.clone(),
        device: ::train::backend::Backend::Flex,
        iterations: a.iterations,
        checkpoint_every: None,
        resume: false,
    })?;
    step("train-tcn: temporal CNN");
    super::avatar::train_tcn(super::avatar::TrainTcnArgs {
        run: run.clone(),
        window: None,
        iterations: a.tcn_iterations,
        loss: None,
        device: ::train::backend::Backend::Flex,
    })?;
    step("eval: held-out frames, clothing from the encoder and from the temporal CNN");
    super::avatar::eval(super::avatar::EvalArgs { run: run.clone(), device: ::train::backend::Backend::Flex })?;
    step("animate: pose-driven avatar on CMU 01_01");
    super::avatar::animate(super::avatar::AnimateArgs {
        run: run.clone(),
        bvh: None,
        out: anim.clone(),
        frames: Some("300..360".parse().map_err(anyhow::Error::msg)?),
        fps: 30.0,
        window: None,
        device: ::train::backend::Backend::Flex,
    })?;
    step("render: textured renders of held-out frames into every capture camera");
    let renders = a.out.join("renders");
    // Every 5th held-out frame (the last 20 % of the dataset's frames).
    let held_out = data::dataset::UvDataset::open(&ds)?.manifest.validation_frames;
    let (first, last) = (held_out[0], held_out[held_out.len() - 1]);
    super::render::run(super::render::RenderArgs {
        run: run.clone(),
        capture: capture.clone(),
        frames: Some(data::frames::FrameRange { start: first, end: Some(last + 1), step: 5 }),
        cameras: "all".into(),
        driver: ::train::render::Driver::Encoder,
        window: None,
        depth_falloff_mm: 10.0,
        no_images: false,
        out: renders.clone(),
        device: ::train::backend::Backend::Flex,
    })?;
    step("done");
    println!("\noutputs:");
    for (what, p) in [
        ("capture (images, segmentation, keypoints, scans, gt/)", &capture),
        ("UV dataset (manifest.json, frames/*.safetensors)", &ds),
        ("run (config.json, metrics.csv, plots/, checkpoints/, eval/, tcn/)", &run),
        ("animation (body_*.obj, clothing_*.obj, textured frame_*.png, animation.gif)", &anim),
        ("renders (report.md; <frame>_<camera>.png: captured | rendered | error)", &renders),
    ] {
        println!("  {what}: {}", p.display());
    }
    if register {
        println!("  registration (report.md, body/, garment/, labels/, tracked/): {}", registered.display());
    }
    Ok(())
}
