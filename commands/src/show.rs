use data::dataset::{LAYERS, UvDataset};
use geometry::uv::{UvMap, write_png};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ShowArgs {
    /// The dataset folder.
    #[arg(long)]
    pub data: PathBuf,
    /// Dataset frame number.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Where the PNGs go (default: `DATASET/show/<frame>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into --out even when it holds files that are not an earlier output of this command.
    #[arg(long)]
    pub force: bool,
}

/// A `[C, S, S]` slice of a tensor as a UV map with the given coverage.
fn planar(values: &[f32], channels: usize, size: usize, mask: Vec<bool>) -> UvMap {
    UvMap::from_planar(values, channels, size, mask)
}

pub fn run(a: ShowArgs) -> anyhow::Result<()> {
    let ds = UvDataset::open(&a.data)?;
    let m = &ds.manifest;
    if !m.frames.contains(&a.frame) {
        anyhow::bail!("{}: frame {} is not in the dataset ({} frames)", a.data.display(), a.frame, m.frames.len());
    }
    let t = ds.read_frame(a.frame)?;
    let out = a.out.unwrap_or_else(|| a.data.join("show").join(format!("{:06}", a.frame)));
    data::staging::claim_folder(&data::staging::OutputPath::new(&out, a.force), "show", &[&a.data])?;
    let mask = |name: &str| -> Vec<bool> { ds.constants[name].bytes.iter().map(|&b| b != 0).collect() };
    let mut written = 0;
    for l in LAYERS {
        let (g, tx, ao) = (m.geometry_size, m.texture_size, m.ao_size);
        write_png(
            &planar(&t[&format!("{l}.geometry")].to_f32(), 3, g, mask(&format!("{l}.geometry_mask"))),
            &out.join(format!("{l}_geometry.png")),
        )?;
        write_png(
            &planar(&t[&format!("{l}.texture_mean")].to_f32(), 3, tx, mask(&format!("{l}.texture_mask"))),
            &out.join(format!("{l}_texture_mean.png")),
        )?;
        write_png(
            &planar(&t[&format!("{l}.ao")].to_f32(), 1, ao, mask(&format!("{l}.ao_mask"))),
            &out.join(format!("{l}_ao.png")),
        )?;
        written += 3;
        let (tex, vis, dir) = (
            t[&format!("{l}.texture")].to_f32(),
            t[&format!("{l}.visibility")].to_f32(),
            t[&format!("{l}.view_dir")].to_f32(),
        );
        let per = tx * tx;
        for (ci, cam) in m.cameras.iter().enumerate() {
            let seen: Vec<bool> = vis[ci * per..(ci + 1) * per].iter().map(|&v| v > 0.0).collect();
            write_png(
                &planar(&tex[ci * 3 * per..(ci + 1) * 3 * per], 3, tx, seen.clone()),
                &out.join(format!("{l}_texture_{cam}.png")),
            )?;
            write_png(
                &planar(&vis[ci * per..(ci + 1) * per], 1, tx, mask(&format!("{l}.texture_mask"))),
                &out.join(format!("{l}_visibility_{cam}.png")),
            )?;
            write_png(
                &planar(&dir[ci * 3 * per..(ci + 1) * 3 * per], 3, tx, mask(&format!("{l}.texture_mask"))),
                &out.join(format!("{l}_view_dir_{cam}.png")),
            )?;
            written += 3;
        }
    }
    crate::say!("wrote {written} PNGs of frame {} to {}", a.frame, out.display());
    super::report(&serde_json::json!({"frame": a.frame, "pngs": written, "out": out}))?;
    Ok(())
}
