//! export-weights and decode: what other tools read — `model.safetensors` for runs trained before
//! checkpoints carried one, and one sample's decoded maps (the Python package compares with them).

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ExportWeightsArgs {
    /// The run whose checkpoints (and `inverse/` checkpoints, and temporal CNNs) get a
    /// `model.safetensors` where they lack one.
    #[arg(long)]
    pub run: PathBuf,
}

pub fn export_weights(a: ExportWeightsArgs) -> anyhow::Result<()> {
    let device = super::device()?;
    let s = train::drive::export_weights::export_run(&a.run, &device)?;
    for p in &s.written {
        crate::say!("wrote {}", p.display());
    }
    crate::say!("{} model.safetensors written, {} already present", s.written.len(), s.present);
    super::report(&s)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct DecodeArgs {
    /// The trained run (its last checkpoint).
    #[arg(long)]
    pub run: PathBuf,
    /// Dataset frame number.
    #[arg(long)]
    pub frame: usize,
    /// Camera index into the dataset's cameras (the view rays' camera).
    #[arg(long, default_value_t = 0)]
    pub camera: usize,
    /// The safetensors file to write (inputs `in.*`, maps `out.body.*`, `out.clothing.*`).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace --out even when it is not an earlier decode's file.
    #[arg(long)]
    pub force: bool,
}

pub fn decode(a: DecodeArgs) -> anyhow::Result<()> {
    data::staging::check_file_replaceable(&a.out, "decode", a.force, train::drive::export_weights::is_decoded_sample)?;
    let device = super::device()?;
    let s = train::drive::export_weights::decode_sample(&a.run, a.frame, a.camera, &a.out, &device)?;
    crate::say!(
        "decoded frame {} from camera {} → {} ({} tensors)",
        s.frame,
        s.camera,
        s.out.display(),
        s.tensors.len()
    );
    super::report(&s)?;
    Ok(())
}
