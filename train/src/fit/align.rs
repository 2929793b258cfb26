//! Photometric texture alignment (the main paper's §5.4; seed §2.1): the **anchor** — the
//! avatar trained on all frames — is fine-tuned by inverse rendering ([`crate::fit::inverse`], Eq. 3)
//! separately on each temporal chunk of the sequence, at the seed's learning rate 1e-4; the
//! chunk's fine-tuned clothing VAE then decodes each of its frames (the encoder's μ of the frame),
//! and that clothing, posed by LBS, becomes the frame's aligned clothing registration (the
//! registration's topology). The inner layer is kept as registered. The result is a registered
//! sequence that `twolayer dataset --registered` reads, so the avatar can be retrained on
//! aligned data.
//!
//! The clothing texture the photos meet while a chunk is fitted is
//! `inverse_rendering.align.texture` ([`TextureMode`]): the network's, fitted along (`decoded`)
//! or held (`frozen`); or one printed pattern for the whole sequence, held, so that only the
//! geometry can move to meet the photos: `shared`, the anchor's view-independent clothing texture
//! averaged over every frame (with each view's residual and shadow), or `photo` (the default),
//! the photos themselves unwrapped ([`data::unwrap`]) onto the anchor's clothing of every frame
//! in every dataset camera and averaged, at `photo_texture_size` texels — finer than the
//! network's maps, so the print's dots and stripes survive (docs/appearance.md measures both).
//!
//! Chunks are the dataset's frames in order, `chunk` at a time (the last may be shorter). Each
//! chunk's fit depends on the chunk alone (its samples, and a seed derived from its index), so
//! `--shard I/N` — shard I of N, a contiguous block of chunks ([`Shard::block`]; or the array index
//! of a Slurm, Kubernetes or AWS Batch task, [`data::shard::from_env`]) — can run in another process or
//! on another machine, and `twolayer merge` joins the shards into what one unsharded run writes.
//!
//! Layout: each chunk's fit is a run folder `OUT.work/chunk-<k>/` (metrics, its last checkpoint;
//! an interrupted alignment continues where it stopped); the sequence is written into
//! `OUT.partial/` and renamed to `OUT` when complete, with `OUT/align.json`: the chunks, and for a
//! synthetic capture the clothing drift ([`data::drift`]) of the input registration and
//! of the aligned one.

use crate::fit::inverse::{InverseOptions, InverseProblem, Photos, TextureMode, fit};
use crate::run::backend::Backend;
use crate::run::batcher::{AvatarBatch, AvatarBatcher, AvatarDataset, Split};
use crate::run::config::AlignTexture;
use crate::run::context::AvatarContext;
use crate::run::error::TrainError;
use crate::run::folder::load_trained;
use burn::data::dataloader::batcher::Batcher;
use burn::data::dataset::Dataset;
use burn::module::Module;
use data::drift::{ClothingDrift, DriftReference};
use data::registered::RegisteredSequence;
use data::staging::{OutputPath, Staged};
use geometry::Vec3;
use geometry::mesh::TriMesh;
use geometry::uv::UvMapping;
use models::avatar::TwoLayerAvatar;
use models::render::host_vertices;
use models::rng::derive_seed;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use data::shard::Shard;

/// How `twolayer align` runs, beyond the run config: command-line overrides.
#[derive(Clone, Debug)]
pub struct AlignOptions {
    /// The backend to fit and decode on.
    pub backend: Backend,
    /// Frames per chunk (default: the config's `inverse_rendering.align.chunk`).
    pub chunk: Option<usize>,
    /// Which block of chunks this process fits (`--shard I/N`; `None`: every chunk).
    pub shard: Option<Shard>,
    /// Iterations per chunk (default: `inverse_rendering.align.iterations`).
    pub iterations: Option<usize>,
    /// (frame, camera) samples per iteration (default: `inverse_rendering.batch_size`).
    pub batch_size: Option<usize>,
    /// Default: `inverse_rendering.align.texture`.
    pub texture: Option<AlignTexture>,
}

impl Default for AlignOptions {
    fn default() -> Self {
        AlignOptions {
            backend: Backend::Flex,
            chunk: None,
            shard: None,
            iterations: None,
            batch_size: None,
            texture: None,
        }
    }
}

/// One chunk's fit, in `align.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ChunkReport {
    /// The chunk's index in the whole sequence (from 0).
    pub index: usize,
    /// Dataset (registration) frames.
    pub frames: Vec<usize>,
    /// Inverse-rendering iterations completed on the chunk.
    pub iterations: usize,
    /// The chunk's last iteration's total loss (Eq. 3).
    pub final_loss: f64,
    /// Wall-clock seconds of the chunk's fit and decode.
    pub seconds: f64,
}

/// `OUT/align.json`: what an alignment did and, for a synthetic capture, how far the clothing
/// drifts before and after.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AlignReport {
    /// The anchor's run folder.
    pub run: PathBuf,
    /// The capture folder whose photos were fitted.
    pub capture: PathBuf,
    /// Frames per chunk.
    pub chunk: usize,
    /// Chunks of the whole sequence.
    pub total_chunks: usize,
    /// The shard that wrote this (`None`: every chunk, or shards merged).
    pub shard: Option<Shard>,
    /// The chunks fitted, in order.
    pub chunks: Vec<ChunkReport>,
    /// The input registration's clothing and the aligned clothing, against the ground truth
    /// (synthetic captures only).
    pub before: Option<ClothingDrift>,
    /// The aligned clothing against the ground truth (synthetic captures only).
    pub after: Option<ClothingDrift>,
    /// Wall-clock seconds of the alignment (the shards' sum when merged).
    pub seconds: f64,
}

/// The chunks of `frames`, `chunk` at a time, and which of them shard `shard` takes.
pub fn plan(frames: &[usize], chunk: usize, shard: Option<Shard>) -> Result<(Vec<Vec<usize>>, Vec<usize>), String> {
    if chunk == 0 {
        return Err("--chunk must be ≥ 1".into());
    }
    if chunk > frames.len() {
        return Err(format!("--chunk {chunk} is longer than the sequence ({} frames)", frames.len()));
    }
    let chunks: Vec<Vec<usize>> = frames.chunks(chunk).map(|c| c.to_vec()).collect();
    let n = chunks.len();
    let mine = match shard {
        None => (0..n).collect(),
        Some(s) => {
            if s.count > n {
                return Err(format!("--shard {s}: {} shards for {n} chunks of {chunk} frames", s.count));
            }
            s.block(n).collect()
        }
    };
    Ok((chunks, mine))
}

/// Camera 0's sample of each of `frames`, as one batch.
fn frame_batch(
    ctx: &AvatarContext,
    set: &AvatarDataset,
    frames: &[usize],
    device: &burn::tensor::Device,
) -> Result<AvatarBatch, TrainError> {
    let items = frames
        .iter()
        .map(|&f| {
            let i =
                set.items().iter().position(|&(ff, c)| ff == f && c == 0).expect("every dataset frame has camera 0");
            set.get(i).map_err(TrainError::sample)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(AvatarBatcher { shapes: ctx.shapes.clone() }.batch(items, device))
}

/// Per frame of `frames` (batched together, camera 0's sample): the posed registered body and
/// the posed clothing — the registered one, and the one `model` decodes from the encoder's μ.
fn layers(
    model: &TwoLayerAvatar,
    ctx: &AvatarContext,
    set: &AvatarDataset,
    frames: &[usize],
    device: &burn::tensor::Device,
) -> Result<[Vec<Vec<Vec3>>; 3], TrainError> {
    let batch = frame_batch(ctx, set, frames, device)?;
    let targets = ctx.targets(&batch);
    let pose = |li: usize, v: burn::tensor::Tensor<3>| ctx.geometry[li].lbs.forward(v, batch.joint_transforms.clone());
    let out = model.forward(AvatarContext::input(&batch), None);
    let decoded = ctx.geometry[1].unposed(out.clothing.decoded.geometry);
    Ok([
        host_vertices(&pose(0, targets[0].vertices.clone())),
        host_vertices(&pose(1, targets[1].vertices.clone())),
        host_vertices(&pose(1, decoded)),
    ])
}

/// The anchor's view-independent clothing texture (normalised units) averaged over `frames`
/// (the encoder's μ of each frame), `[1, 3, T, T]`, detached.
fn mean_clothing_texture(
    model: &TwoLayerAvatar,
    ctx: &AvatarContext,
    set: &AvatarDataset,
    frames: &[usize],
    device: &burn::tensor::Device,
) -> Result<burn::tensor::Tensor<4>, TrainError> {
    let mut sum: Option<burn::tensor::Tensor<4>> = None;
    for part in frames.chunks(16) {
        let batch = frame_batch(ctx, set, part, device)?;
        let t = model.forward(AvatarContext::input(&batch), None).clothing.decoded.texture.detach().sum_dim(0);
        sum = Some(match sum {
            Some(s) => s + t,
            None => t,
        });
    }
    Ok(sum.expect("at least one frame") / frames.len() as f64)
}

/// The photos unwrapped onto the anchor's clothing (decoded from the encoder's μ of each of
/// `frames`, posed, with the registered body as occluder) in every dataset camera and averaged:
/// `[1, 3, T, T]` (0–255) and the mask of the texels some photo saw, `[1, 1, T, T]`.
fn photo_texture(
    model: &TwoLayerAvatar,
    ctx: &AvatarContext,
    set: &AvatarDataset,
    photos: &Photos,
    reg: &RegisteredSequence,
    frames: &[usize],
    size: usize,
    device: &burn::tensor::Device,
) -> Result<(burn::tensor::Tensor<4>, burn::tensor::Tensor<4>), TrainError> {
    let mut scenes = Vec::new();
    for part in frames.chunks(16) {
        let [body, _, clothing] = layers(model, ctx, set, part, device)?;
        for ((&f, b), c) in part.iter().zip(body).zip(clothing) {
            let cf = reg.capture_frames.get(f).copied().unwrap_or(f);
            let meshes =
                vec![TriMesh::new(b, reg.body.mesh.faces.clone()), TriMesh::new(c, reg.garment.mesh.faces.clone())];
            scenes.push((cf, meshes));
        }
    }
    let g = &reg.garment;
    let mapping = UvMapping::new(&g.mesh.faces, g.mesh.num_vertices(), &g.uv, size, size)?;
    let tolerance = data::dataset::build::DatasetOptions::default().visibility_tolerance_mm;
    let (mean, seen) =
        data::unwrap::mean_texture(&photos.capture, photos.capture_cameras(), &scenes, 1, &mapping, tolerance)?;
    let mask: Vec<f32> = seen.iter().map(|&c| (c > 0.0) as u8 as f32).collect();
    use burn::tensor::{Tensor, TensorData};
    Ok((
        Tensor::from_data(TensorData::new(mean, [1, 3, size, size]), device),
        Tensor::from_data(TensorData::new(mask, [1, 1, size, size]), device),
    ))
}

/// `twolayer align` (see the module doc).
///
/// ~120 lines in the order of the module doc's layout: plan, photo texture, one fit per chunk
/// (resumable), decode, write and score.
pub fn align(
    run: &Path,
    capture: &Path,
    out: impl Into<OutputPath>,
    opts: &AlignOptions,
    progress: &(dyn Fn(&str, usize, usize) + Sync),
) -> Result<AlignReport, TrainError> {
    let timer = std::time::Instant::now();
    let out = out.into();
    // Refused before the work starts, and written whole or not at all (`data::staging`).
    data::staging::check_replaceable(&out, "align", &[run, capture])?;
    // Decoding without gradients runs on the plain device (`decode`): an autodiff forward
    // without a backward keeps its graph's memory.
    let decode = opts.backend.device().map_err(TrainError::Device)?;
    let device = decode.clone().autodiff();
    let (cfg, anchor, ds, ctx) = load_trained(run, &device)?;
    let ir = cfg.inverse_rendering.clone();
    let chunk = opts.chunk.unwrap_or(ir.align.chunk);
    let iterations = opts.iterations.unwrap_or(ir.align.iterations);
    let frames = ds.manifest.frames.clone();
    let (chunks, mine) = plan(&frames, chunk, opts.shard).map_err(|e| TrainError::invalid(&ds.root, e))?;
    let ds = Arc::new(ds);
    let set = AvatarDataset::new(ds.clone(), Split::All);
    let reference = DriftReference::open(capture)?;
    let decode_ctx = AvatarContext::new(&cfg, &ds, &decode)?;
    let mut problem = InverseProblem::new(&cfg, ds.clone(), ctx, capture, Some(&chunks[mine[0]]), &device)?;
    problem.texture = match opts.texture.unwrap_or(ir.align.texture) {
        AlignTexture::Decoded => TextureMode::Decoded,
        AlignTexture::Frozen => TextureMode::Frozen,
        AlignTexture::Shared => {
            let mean = mean_clothing_texture(&anchor.valid(), &decode_ctx, &set, &frames, &decode)?;
            TextureMode::Shared(burn::tensor::Tensor::from_data(mean.into_data(), &device))
        }
        AlignTexture::Photo => {
            // Unwrapped from the photos at full size, whatever `image_scale` the fit uses.
            let photos = Photos::open(&ds, capture, 1)?;
            let size = ir.align.photo_texture_size;
            let (texture, mask) =
                photo_texture(&anchor.valid(), &decode_ctx, &set, &photos, &ds.registration, &frames, size, &decode)?;
            let move_to = |t: burn::tensor::Tensor<4>| burn::tensor::Tensor::from_data(t.into_data(), &device);
            TextureMode::Photo { texture: move_to(texture), mask: move_to(mask) }
        }
    };
    let work = data::staging::sibling(&out.path, "work");
    let staged = Staged::begin(&out, "align", &[run, capture])?;
    let staging = staged.dir().to_path_buf();
    let reg = &ds.registration;
    let mine_frames: Vec<usize> = mine.iter().flat_map(|&k| chunks[k].iter().copied()).collect();
    let mut seq = reg.clone();
    seq.root = staging.clone();
    seq.poses = mine_frames.iter().map(|&f| reg.poses[f].clone()).collect();
    seq.capture_frames = mine_frames.iter().map(|&f| reg.capture_frames.get(f).copied().unwrap_or(f)).collect();
    seq.write_header(&staging)?;
    let mut optimizer = ir.optimizer.clone();
    optimizer.learning_rate = ir.align.learning_rate;
    let fit_opts = InverseOptions {
        backend: opts.backend,
        batch_size: opts.batch_size,
        resume: true,
        ..InverseOptions::default()
    };
    let (mut reports, mut before, mut after) = (Vec::new(), Vec::new(), Vec::new());
    let mut next = 0;
    for (done, &k) in mine.iter().enumerate() {
        progress("align", done, mine.len());
        let chunk_timer = std::time::Instant::now();
        problem.select(&chunks[k])?;
        let label = format!("chunk {}/{}", k + 1, chunks.len());
        let inner = |it: usize, total: usize, _loss: f64, _rate: f64| progress(&label, it, total);
        let dir = work.join(format!("chunk-{k:04}"));
        let seed = derive_seed(ir.seed, k as u64);
        let (model, summary) =
            fit(&cfg, &problem, &anchor, &dir, &optimizer, iterations, seed, &fit_opts, &device, &inner)?;
        let [body, registered, aligned] = layers(&model.valid(), &decode_ctx, &set, &chunks[k], &decode)?;
        for (i, &f) in chunks[k].iter().enumerate() {
            let cf = reg.capture_frames.get(f).copied().unwrap_or(f);
            let b = TriMesh::new(body[i].clone(), reg.body.mesh.faces.clone());
            let g = TriMesh::new(aligned[i].clone(), reg.garment.mesh.faces.clone());
            RegisteredSequence::write_frame(&staging, next, &b, &g)?;
            before.push((cf, registered[i].clone()));
            after.push((cf, aligned[i].clone()));
            next += 1;
        }
        reports.push(ChunkReport {
            index: k,
            frames: chunks[k].clone(),
            iterations: summary.iterations,
            final_loss: summary.final_loss,
            seconds: chunk_timer.elapsed().as_secs_f64(),
        });
    }
    progress("align", mine.len(), mine.len());
    let score = |frames: &[(usize, Vec<Vec3>)]| -> Result<Option<ClothingDrift>, TrainError> {
        Ok(match &reference {
            Some(r) => Some(r.score(&reg.garment_to_body, frames)?),
            None => None,
        })
    };
    let report = AlignReport {
        run: run.to_path_buf(),
        capture: capture.to_path_buf(),
        chunk,
        total_chunks: chunks.len(),
        shard: opts.shard,
        chunks: reports,
        before: score(&before)?,
        after: score(&after)?,
        seconds: timer.elapsed().as_secs_f64(),
    };
    crate::run::folder::write_json(&staging.join("align.json"), &report)?;
    staged.commit()?;
    Ok(report)
}

/// The `align.json` of the alignment that the shards `parts` (every shard of one task once,
/// `data::shard::check_shards`) make together: their chunks in order, and the clothing drift
/// before and after over all their frames, scored as the unsplit `align` scores it (the
/// registered clothing of each chunk posed like the fit's, the aligned clothing from the
/// shards' frames). `seconds` is the shards' sum. The sequence itself is joined by
/// `register::merge` (`twolayer merge` writes both).
pub fn merged_report(parts: &[PathBuf], backend: Backend) -> Result<AlignReport, TrainError> {
    let shards = crate::run::shards::read_shards(parts, "align.json", |r: &AlignReport| r.shard)?
        .into_iter()
        .map(|(p, r)| Ok((r, RegisteredSequence::open(p)?)))
        .collect::<Result<Vec<_>, TrainError>>()?;
    let (first, _) = &shards[0];
    let chunks: Vec<ChunkReport> = shards.iter().flat_map(|(r, _)| r.chunks.clone()).collect();
    if chunks.iter().map(|c| c.index).ne(0..first.total_chunks) {
        return Err(TrainError::invalid(
            &parts[0],
            format!(
                "the shards hold chunks {:?} of the task's {}",
                chunks.iter().map(|c| c.index).collect::<Vec<_>>(),
                first.total_chunks
            ),
        ));
    }
    let decode = backend.device().map_err(TrainError::Device)?;
    let (cfg, _, ds, _) = load_trained(&first.run, &decode)?;
    let reg = ds.registration.clone();
    let ds = Arc::new(ds);
    let set = AvatarDataset::new(ds.clone(), Split::All);
    let ctx = AvatarContext::new(&cfg, &ds, &decode)?;
    let (mut before, mut after) = (Vec::new(), Vec::new());
    let mut aligned = shards.iter().flat_map(|(_, seq)| (0..seq.num_frames()).map(move |i| seq.garment_vertices(i)));
    for c in &chunks {
        let registered = registered_clothing(&ctx, &set, &c.frames, &decode)?;
        for (&f, v) in c.frames.iter().zip(registered) {
            let cf = reg.capture_frames.get(f).copied().unwrap_or(f);
            let a = aligned.next().ok_or_else(|| TrainError::invalid(&parts[0], "fewer frames than chunks"))??;
            before.push((cf, v));
            after.push((cf, a));
        }
    }
    let reference = DriftReference::open(&first.capture)?;
    let score = |frames: &[(usize, Vec<Vec3>)]| -> Result<Option<ClothingDrift>, TrainError> {
        Ok(match &reference {
            Some(r) => Some(r.score(&reg.garment_to_body, frames)?),
            None => None,
        })
    };
    Ok(AlignReport {
        shard: None,
        before: score(&before)?,
        after: score(&after)?,
        seconds: shards.iter().map(|(r, _)| r.seconds).sum(),
        chunks,
        ..first.clone()
    })
}

/// Per frame of `frames` (batched as [`layers`] batches them): the posed registered clothing.
fn registered_clothing(
    ctx: &AvatarContext,
    set: &AvatarDataset,
    frames: &[usize],
    device: &burn::tensor::Device,
) -> Result<Vec<Vec<Vec3>>, TrainError> {
    let batch = frame_batch(ctx, set, frames, device)?;
    let targets = ctx.targets(&batch);
    Ok(host_vertices(&ctx.geometry[1].lbs.forward(targets[1].vertices.clone(), batch.joint_transforms.clone())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_contiguous_blocks_that_cover_every_chunk_once() {
        let frames: Vec<usize> = (10..27).collect(); // 17 frames
        let (chunks, all) = plan(&frames, 5, None).unwrap();
        assert_eq!(chunks.iter().map(Vec::len).collect::<Vec<_>>(), vec![5, 5, 5, 2]);
        assert_eq!(all, vec![0, 1, 2, 3]);
        for n in 1..=4 {
            let mut seen = Vec::new();
            for i in 1..=n {
                let (_, mine) = plan(&frames, 5, Some(Shard { index: i, count: n })).unwrap();
                assert!(mine.windows(2).all(|w| w[1] == w[0] + 1), "shard {i}/{n}: {mine:?}");
                seen.extend(mine);
            }
            assert_eq!(seen, all, "{n} shards");
        }
        assert!(plan(&frames, 18, None).unwrap_err().contains("longer than the sequence (17 frames)"));
        assert!(plan(&frames, 0, None).is_err());
        assert!(plan(&frames, 5, Some(Shard { index: 1, count: 5 })).unwrap_err().contains("5 shards for 4 chunks"));
        for bad in ["3/2", "0/2", "1", "a/b", "1/0"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        assert_eq!("2/3".parse::<Shard>().unwrap(), Shard { index: 2, count: 3 });
        assert_eq!(data::staging::sibling(Path::new("/x/out.v2"), "work"), Path::new("/x/out.v2.work"));
    }
}
