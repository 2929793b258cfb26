//! Building the UV dataset from a capture and its registered two-layer meshes — or, for the
//! single-layer baseline, from the registration's tracked single-layer surfaces alone
//! ([`DatasetLayers::Single`]: one layer, body topology, body UVs and skinning).

use super::manifest::{ClothingUv, FORMAT, GeometryFloor, LAYERS, LayerInfo, Manifest, SINGLE_LAYER, tensor_docs};
use crate::capture::{Capture, frame_name};
use crate::error::{DataError, Result};
use crate::frames::FrameRange;
use crate::hash::sha256_file;
use crate::image::Image8;
use crate::registered::{RegisteredSequence, Template};
use crate::tensors::{HostTensor, TensorMap, write_tensors};
use crate::unwrap::{seen_colour, texel_points};
use geometry::lbs::{inverse_lbs, skinning_transforms, transforms_3x4};
use geometry::mesh::TriMesh;
use geometry::raster::{Fragments, rasterize};
use geometry::rig::SkinWeights;
use geometry::skeleton::forward_kinematics;
use geometry::spatial::{TriangleBvh, ambient_occlusion};
use geometry::uv::{UvMap, UvMapping, from_uv_vec3, to_uv, to_uv_vec3};
use geometry::{Mat3, Vec3};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Debug)]
pub struct DatasetOptions {
    /// Geometry UV map size (square, power of two).
    pub geometry_size: usize,
    pub texture_size: usize,
    pub ao_size: usize,
    /// Cameras whose textures are stored (None: every camera of the capture).
    pub cameras: Option<Vec<String>>,
    pub ao_rays: usize,
    pub ao_distance_mm: f32,
    /// A texel is visible in a camera when its surface point is within this of the depth buffer.
    pub visibility_tolerance_mm: f32,
    /// The last fraction of the frames is held out for validation.
    pub validation_fraction: f32,
    /// The registered frames held out for validation instead of the last fraction (e.g. a
    /// motion segment in the middle of a long capture; the frames on both sides train).
    pub validation_frames: Option<FrameRange>,
    pub layers: DatasetLayers,
    /// The clothing layer's texture layout (two-layer datasets).
    pub clothing_uv: ClothingUv,
}

/// Which meshes of a registered sequence the dataset holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DatasetLayers {
    /// The inner layer and the clothing (`body`, `clothing`).
    #[default]
    Two,
    /// The tracked single-layer surface (`single`, body topology): the baseline's one mesh.
    Single,
}

/// The margin a [`ClothingUv::Fill`] layout keeps at the map's edges, in texels of the geometry
/// map (the bilinear reads of a vertex on the chart's edge stay inside the map).
pub const FILL_MARGIN_TEXELS: f32 = 2.0;

impl Default for DatasetOptions {
    fn default() -> Self {
        DatasetOptions {
            geometry_size: 64,
            texture_size: 64,
            ao_size: 32,
            cameras: None,
            ao_rays: 24,
            ao_distance_mm: 300.0,
            visibility_tolerance_mm: 8.0,
            validation_fraction: 0.2,
            validation_frames: None,
            layers: DatasetLayers::Two,
            clothing_uv: ClothingUv::Template,
        }
    }
}

/// One layer's constant data and where its posed meshes come from.
struct LayerData<'a> {
    name: &'static str,
    template: &'a Template,
    weights: &'a SkinWeights,
    /// The posed vertices of a registered frame (mm).
    read: fn(&RegisteredSequence, usize) -> Result<Vec<Vec3>>,
    geo: UvMapping,
    tex: UvMapping,
    ao: UvMapping,
}

impl<'a> LayerData<'a> {
    fn new(
        name: &'static str,
        template: &'a Template,
        weights: &'a SkinWeights,
        read: fn(&RegisteredSequence, usize) -> Result<Vec<Vec3>>,
        opts: &DatasetOptions,
    ) -> Result<LayerData<'a>> {
        let nv = template.mesh.num_vertices();
        let m = |s| UvMapping::new(&template.mesh.faces, nv, &template.uv, s, s).map_err(DataError::from);
        let (geo, tex, ao) = (m(opts.geometry_size)?, m(opts.texture_size)?, m(opts.ao_size)?);
        Ok(LayerData { name, template, weights, read, geo, tex, ao })
    }

    fn posed(&self, seq: &RegisteredSequence, f: usize) -> Result<TriMesh> {
        Ok(TriMesh::new((self.read)(seq, f)?, self.template.mesh.faces.clone()))
    }
}

/// Statistics a training frame contributes, per layer and channel: (count, Σx, Σx²); and per
/// layer the geometry map's floor: (vertices, Σ distance, Σ distance²) between each vertex and
/// the map's reading of it (mm).
#[derive(Clone)]
struct Sums {
    geo: Vec<[[f64; 3]; 3]>,
    tex: Vec<[[f64; 3]; 3]>,
    floor: Vec<[f64; 3]>,
}

impl Sums {
    fn add(acc: &mut [[f64; 3]; 3], channel: usize, v: f64) {
        acc[channel][0] += 1.0;
        acc[channel][1] += v;
        acc[channel][2] += v * v;
    }
    fn new(layers: usize) -> Sums {
        Sums { geo: vec![[[0.0; 3]; 3]; layers], tex: vec![[[0.0; 3]; 3]; layers], floor: vec![[0.0; 3]; layers] }
    }
    fn merge(&mut self, o: &Sums) {
        for l in 0..self.geo.len() {
            (0..3).for_each(|m| self.floor[l][m] += o.floor[l][m]);
            for k in 0..3 {
                for m in 0..3 {
                    self.geo[l][k][m] += o.geo[l][k][m];
                    self.tex[l][k][m] += o.tex[l][k][m];
                }
            }
        }
    }
    /// (mean, standard deviation) per channel.
    fn stats(acc: &[[f64; 3]; 3]) -> ([f32; 3], [f32; 3]) {
        let mut mean = [0.0; 3];
        let mut std = [0.0; 3];
        for k in 0..3 {
            let n = acc[k][0].max(1.0);
            let m = acc[k][1] / n;
            mean[k] = m as f32;
            std[k] = (acc[k][2] / n - m * m).max(0.0).sqrt() as f32;
        }
        (mean, std)
    }
}

/// Builds `out` (whole or not at all: [`crate::staging`]) from the capture's images and the
/// registered meshes; `progress(done, total)`.
pub fn build_dataset(
    capture: &Capture,
    seq: &RegisteredSequence,
    registered_label: &str,
    opts: &DatasetOptions,
    out: impl Into<crate::staging::OutputPath>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Manifest> {
    let inputs = [capture.root.as_path(), seq.root.as_path()];
    crate::staging::write_folder(&out.into(), "dataset", &inputs, |dir| {
        build_into(capture, seq, registered_label, opts, dir, progress)
    })
}

fn build_into(
    capture: &Capture,
    seq: &RegisteredSequence,
    registered_label: &str,
    opts: &DatasetOptions,
    out: &Path,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Manifest> {
    let n = seq.num_frames();
    check_inputs(capture, seq, opts, out)?;
    let filled;
    let seq = match opts.clothing_uv {
        ClothingUv::Template => seq,
        ClothingUv::Fill => {
            let mut s = seq.clone();
            s.garment.uv = s.garment.uv.filled(FILL_MARGIN_TEXELS / opts.geometry_size as f32);
            filled = s;
            &filled
        }
    };
    let cams = camera_indices(capture, opts)?;
    let (train_frames, validation_frames) = split_frames(n, opts).map_err(|e| DataError::invalid(out, e))?;
    let layer = |name, template, weights, read| LayerData::new(name, template, weights, read, opts);
    let layers = match opts.layers {
        DatasetLayers::Two => vec![
            layer(LAYERS[0], &seq.body, &seq.body_weights, RegisteredSequence::body_vertices)?,
            layer(LAYERS[1], &seq.garment, &seq.garment_weights, RegisteredSequence::garment_vertices)?,
        ],
        DatasetLayers::Single => {
            vec![layer(SINGLE_LAYER, &seq.body, &seq.body_weights, RegisteredSequence::tracked_vertices)?]
        }
    };
    let unposed = Unposed::of(capture, seq, &layers)?;

    let frames_dir = out.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| DataError::io(&frames_dir, e))?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let ctx = FrameContext { capture, seq, opts, cams: &cams, layers: &layers, unposed: &unposed };
    let sums: Vec<Result<Sums>> = (0..n)
        .into_par_iter()
        .map(|f| {
            let (t, sums) = ctx.frame_tensors(f)?;
            write_tensors(&frames_dir.join(format!("{}.safetensors", frame_name(f))), &t)?;
            progress(done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1, n);
            // Normalisation statistics come from the training frames only.
            Ok(if validation_frames.binary_search(&f).is_err() { sums } else { Sums::new(layers.len()) })
        })
        .collect();
    let mut total = Sums::new(layers.len());
    for s in sums {
        total.merge(&s?);
    }
    write_tensors(&out.join("constants.safetensors"), &constants(&unposed.means, &layers))?;
    seq.write_header(&out.join("registration"))?;
    let mut layer_info = BTreeMap::new();
    for (li, l) in layers.iter().enumerate() {
        let t = l.template;
        let (_, geometry_std) = Sums::stats(&total.geo[li]);
        let (texture_mean, texture_std) = Sums::stats(&total.tex[li]);
        let [count, sum, sum_sq] = total.floor[li];
        let info = LayerInfo {
            vertices: t.mesh.num_vertices(),
            faces: t.mesh.faces.len(),
            geometry_std,
            geometry_floor_mm: Some(GeometryFloor {
                mean: (sum / count.max(1.0)) as f32,
                rms: (sum_sq / count.max(1.0)).sqrt() as f32,
            }),
            texture_mean,
            texture_std,
        };
        layer_info.insert(l.name.to_string(), info);
    }
    let manifest = Manifest {
        format: FORMAT.into(),
        version: 1,
        units: "mm".into(),
        capture: capture.root.display().to_string(),
        registered: registered_label.to_string(),
        frames: (0..n).collect(),
        train_frames,
        validation_frames,
        cameras: cams.iter().map(|&c| capture.meta.cameras[c].clone()).collect(),
        geometry_size: opts.geometry_size,
        texture_size: opts.texture_size,
        ao_size: opts.ao_size,
        pose_dim: seq.poses[0].pose_vector().len(),
        face_dim: unposed.face_keypoints.len() * 3,
        num_joints: seq.rig.len(),
        layers: layer_info,
        clothing_uv: opts.clothing_uv,
        hashes: input_hashes(capture, seq)?,
        tensors: tensor_descriptions(&layers),
    };
    crate::capture::write_json(&out.join("manifest.json"), &manifest)?;
    Ok(manifest)
}

/// The registered frames must be capture frames, and the map sizes powers of two.
fn check_inputs(capture: &Capture, seq: &RegisteredSequence, opts: &DatasetOptions, out: &Path) -> Result<()> {
    // Registered frame f was captured as capture frame seq.capture_frames[f].
    if let Some(&f) = seq.capture_frames.iter().find(|&&f| f >= capture.meta.num_frames) {
        return Err(DataError::invalid(
            &seq.root,
            format!(
                "registered capture frame {f}, but the capture {} has {} frames",
                capture.root.display(),
                capture.meta.num_frames
            ),
        ));
    }
    if seq.num_frames() == 0 {
        return Err(DataError::invalid(&seq.root, "no registered frames"));
    }
    if opts.layers == DatasetLayers::Single && opts.clothing_uv != ClothingUv::Template {
        return Err(DataError::invalid(
            out,
            "a single-layer dataset has no clothing layer to lay out (clothing UV 'fill')",
        ));
    }
    for (k, s) in [("geometry", opts.geometry_size), ("texture", opts.texture_size), ("ao", opts.ao_size)] {
        if !s.is_power_of_two() || s < 8 {
            return Err(DataError::invalid(out, format!("{k} size {s} must be a power of two ≥ 8")));
        }
    }
    Ok(())
}

/// The training and the held-out registered frames (each ascending): `opts.validation_frames`,
/// or the last `opts.validation_fraction` of the `n` frames. At least one frame trains.
fn split_frames(n: usize, opts: &DatasetOptions) -> std::result::Result<(Vec<usize>, Vec<usize>), String> {
    let held: Vec<usize> = match &opts.validation_frames {
        Some(r) => r.frames(n).map_err(|e| format!("validation frames {r}: {e}"))?,
        None => {
            let n_val = ((n as f32 * opts.validation_fraction).round() as usize).min(n.saturating_sub(1));
            (n - n_val..n).collect()
        }
    };
    let train: Vec<usize> = (0..n).filter(|f| held.binary_search(f).is_err()).collect();
    if train.is_empty() {
        return Err(format!("validation frames hold out all {n} registered frames: none is left to train on"));
    }
    Ok((train, held))
}

/// The capture cameras whose textures are stored (`opts.cameras` by name, or all).
fn camera_indices(capture: &Capture, opts: &DatasetOptions) -> Result<Vec<usize>> {
    match &opts.cameras {
        None => Ok((0..capture.cameras.len()).collect()),
        Some(names) => names
            .iter()
            .map(|c| {
                capture
                    .meta
                    .cameras
                    .iter()
                    .position(|n| n == c)
                    .ok_or_else(|| DataError::invalid(&capture.root, format!("no camera '{c}'")))
            })
            .collect(),
    }
}

/// Pass 1: every frame's layers unposed (inverse LBS with the frame's pose) and their means; the
/// face keypoints in the head joint's frame and their mean.
struct Unposed {
    /// Per frame: each layer's unposed vertices, and the face keypoints.
    frames: Vec<(Vec<Vec<Vec3>>, Vec<Vec3>)>,
    means: Vec<Vec<Vec3>>,
    face_mean: Vec<Vec3>,
    /// The capture's keypoints on the surface (the face's).
    face_keypoints: Vec<usize>,
}

impl Unposed {
    fn of(capture: &Capture, seq: &RegisteredSequence, layers: &[LayerData]) -> Result<Unposed> {
        let n = seq.num_frames();
        let head = seq.rig.index("Head");
        let face_keypoints: Vec<usize> =
            (0..capture.meta.keypoint_names.len()).filter(|&k| capture.meta.keypoint_on_surface[k]).collect();
        let frames: Vec<Result<(Vec<Vec<Vec3>>, Vec<Vec3>)>> = (0..n)
            .into_par_iter()
            .map(|f| {
                let fk = forward_kinematics(&seq.rig, &seq.poses[f]);
                let t = skinning_transforms(&seq.rig, &fk);
                let unposed = layers
                    .iter()
                    .map(|l| Ok(inverse_lbs(&(l.read)(seq, f)?, l.weights, &t)))
                    .collect::<Result<Vec<_>>>()?;
                let face = match head {
                    Some(h) if !face_keypoints.is_empty() => {
                        let k3 = capture.read_keypoints3d(seq.capture_frames[f])?;
                        face_keypoints
                            .iter()
                            .map(|&k| fk.rotations[h].transpose() * (k3[k] - fk.positions[h]))
                            .collect()
                    }
                    _ => Vec::new(),
                };
                Ok((unposed, face))
            })
            .collect();
        let frames: Vec<(Vec<Vec<Vec3>>, Vec<Vec3>)> = frames.into_iter().collect::<Result<_>>()?;
        let means: Vec<Vec<Vec3>> = (0..layers.len())
            .map(|l| {
                let nv = frames[0].0[l].len();
                let mut m = vec![Vec3::ZERO; nv];
                for (v, _) in &frames {
                    m.iter_mut().zip(&v[l]).for_each(|(a, b)| *a += *b);
                }
                m.iter().map(|s| *s / n as f32).collect()
            })
            .collect();
        let face_mean: Vec<Vec3> =
            (0..face_keypoints.len()).map(|k| frames.iter().map(|(_, f)| f[k]).sum::<Vec3>() / n as f32).collect();
        Ok(Unposed { frames, means, face_mean, face_keypoints })
    }
}

/// What every frame's tensors are made from.
struct FrameContext<'a> {
    capture: &'a Capture,
    seq: &'a RegisteredSequence,
    opts: &'a DatasetOptions,
    cams: &'a [usize],
    layers: &'a [LayerData<'a>],
    unposed: &'a Unposed,
}

impl FrameContext<'_> {
    /// One frame's tensors (the manifest's "tensors") and its contribution to the statistics.
    fn frame_tensors(&self, f: usize) -> Result<(TensorMap, Sums)> {
        let (capture, seq) = (self.capture, self.seq);
        let pose = &seq.poses[f];
        let fk = forward_kinematics(&seq.rig, pose);
        let transforms = skinning_transforms(&seq.rig, &fk);
        let posed = self.layers.iter().map(|l| l.posed(seq, f)).collect::<Result<Vec<_>>>()?;
        let normals: Vec<Vec<Vec3>> = posed.iter().map(|m| m.vertex_normals()).collect();
        let meshes: Vec<&TriMesh> = posed.iter().collect();
        let views: Vec<(Image8, Fragments)> = self
            .cams
            .iter()
            .map(|&c| {
                Ok((capture.read_image(c, seq.capture_frames[f])?, rasterize(&capture.cameras[c], &meshes, false)))
            })
            .collect::<Result<_>>()?;
        let bvhs: Vec<TriangleBvh> = posed.iter().map(TriangleBvh::new).collect();
        let scene = Scene { posed: &posed, normals: &normals, views: &views, occluders: bvhs.iter().collect() };
        let root_t = fk.rotations[0].transpose();
        let mut t = TensorMap::new();
        let mut sums = Sums::new(self.layers.len());
        for li in 0..self.layers.len() {
            self.layer_tensors(f, li, &scene, root_t, &mut t, &mut sums);
        }
        t.insert("pose".into(), HostTensor::f32(&[pose.pose_vector().len()], &pose.pose_vector()));
        let face: Vec<Vec3> =
            self.unposed.frames[f].1.iter().zip(&self.unposed.face_mean).map(|(a, b)| *a - *b).collect();
        t.insert("face".into(), HostTensor::f32(&[face.len() * 3], &flat(&face)));
        t.insert("root_rotation".into(), HostTensor::f32(&[3, 3], &mat_rows(fk.rotations[0])));
        let jt = transforms_3x4(&transforms);
        t.insert("joint_transforms".into(), HostTensor::f32(&[seq.rig.len(), 3, 4], &jt));
        Ok((t, sums))
    }

    /// Layer `li`'s maps of frame `f`: geometry (unposed, mean subtracted), each camera's
    /// unwrapped texture with visibility and view directions, the mean-view texture, ambient
    /// occlusion from every layer.
    fn layer_tensors(&self, f: usize, li: usize, scene: &Scene, root_t: Mat3, t: &mut TensorMap, sums: &mut Sums) {
        let (ld, name) = (&self.layers[li], self.layers[li].name);
        let (tsz, asz, gsz) = (self.opts.texture_size, self.opts.ao_size, self.opts.geometry_size);
        let unposed: Vec<Vec3> =
            self.unposed.frames[f].0[li].iter().zip(&self.unposed.means[li]).map(|(a, b)| *a - *b).collect();
        let geo = to_uv_vec3(&ld.geo, &unposed);
        for i in (0..gsz * gsz).filter(|&i| geo.mask[i]) {
            (0..3).for_each(|k| Sums::add(&mut sums.geo[li], k, geo.data[3 * i + k] as f64));
        }
        let floor = map_floor(&ld.geo, &geo, &unposed);
        (0..3).for_each(|m| sums.floor[li][m] += floor[m]);
        t.insert(format!("{name}.geometry"), HostTensor::f32(&[3, gsz, gsz], &geo.to_planar()));
        t.insert(format!("{name}.vertices"), HostTensor::f32(&[unposed.len(), 3], &flat(&unposed)));
        // Textures: unwrap each camera's image onto the texels it sees.
        let nc = self.cams.len();
        let mut tex = vec![0u8; nc * 3 * tsz * tsz];
        let mut vis = vec![0u8; nc * tsz * tsz];
        let mut dirs = vec![0f32; nc * 3 * tsz * tsz];
        let mut mean = vec![0f32; 3 * tsz * tsz];
        let mut mean_w = vec![0f32; tsz * tsz];
        let points = texel_points(&ld.tex, &scene.posed[li].positions, &scene.normals[li]);
        for (i, &(p, nrm)) in points.iter().enumerate().filter_map(|(i, p)| p.as_ref().map(|p| (i, p))) {
            for (ci, &c) in self.cams.iter().enumerate() {
                let cam = &self.capture.cameras[c];
                let d = root_t * (p - cam.centre()).normalize();
                for k in 0..3 {
                    dirs[(ci * 3 + k) * tsz * tsz + i] = d[k];
                }
                let (im, frags) = &scene.views[ci];
                let Some(c) = seen_colour(p, nrm, li, cam, im, frags, self.opts.visibility_tolerance_mm) else {
                    continue;
                };
                vis[ci * tsz * tsz + i] = 1;
                for k in 0..3 {
                    tex[(ci * 3 + k) * tsz * tsz + i] = c[k].round() as u8;
                    mean[k * tsz * tsz + i] += c[k];
                }
                mean_w[i] += 1.0;
            }
        }
        let mean_u8: Vec<u8> = (0..3 * tsz * tsz)
            .map(|j| {
                let w = mean_w[j % (tsz * tsz)];
                if w > 0.0 { (mean[j] / w).round() as u8 } else { 0 }
            })
            .collect();
        for i in (0..tsz * tsz).filter(|&i| mean_w[i] > 0.0) {
            (0..3).for_each(|k| Sums::add(&mut sums.tex[li], k, mean_u8[k * tsz * tsz + i] as f64));
        }
        t.insert(format!("{name}.texture_mean"), HostTensor::u8(&[3, tsz, tsz], mean_u8));
        t.insert(format!("{name}.texture"), HostTensor::u8(&[nc, 3, tsz, tsz], tex));
        t.insert(format!("{name}.visibility"), HostTensor::u8(&[nc, tsz, tsz], vis));
        t.insert(format!("{name}.view_dir"), HostTensor::f16(&[nc, 3, tsz, tsz], &dirs));
        // Ambient occlusion from every layer, per vertex, into UV space.
        let (opts, layer) = (self.opts, &scene.posed[li]);
        let ao = ambient_occlusion(
            &scene.occluders,
            &layer.positions,
            &scene.normals[li],
            opts.ao_rays,
            opts.ao_distance_mm,
            0.5,
        );
        t.insert(format!("{name}.ao"), HostTensor::f32(&[1, asz, asz], &to_uv(&ld.ao, &ao, 1).data));
    }
}

/// One frame's posed layers, their normals, each camera's photo and fragments, and the layers'
/// trees (the occluders of the ambient occlusion).
struct Scene<'a> {
    posed: &'a [TriMesh],
    normals: &'a [Vec<Vec3>],
    views: &'a [(Image8, Fragments)],
    occluders: Vec<&'a TriangleBvh>,
}

/// Per-layer mean shapes and UV coverage masks.
fn constants(means: &[Vec<Vec3>], layers: &[LayerData]) -> TensorMap {
    let mut constants = TensorMap::new();
    for (li, name) in layers.iter().map(|l| l.name).enumerate() {
        constants.insert(format!("{name}.mean"), HostTensor::f32(&[means[li].len(), 3], &flat(&means[li])));
        for (kind, m) in [("geometry", &layers[li].geo), ("texture", &layers[li].tex), ("ao", &layers[li].ao)] {
            let mask: Vec<u8> = m.coverage().iter().map(|&c| u8::from(c)).collect();
            let s = m.raster.width;
            constants.insert(format!("{name}.{kind}_mask"), HostTensor::u8(&[s, s], mask));
        }
    }
    constants
}

/// SHA-256 of the capture's and the registration's files; a synthetic capture adds the hashes of
/// the real assets it was made from.
fn input_hashes(capture: &Capture, seq: &RegisteredSequence) -> Result<BTreeMap<String, String>> {
    let mut hashes = BTreeMap::new();
    for (k, p) in [
        ("capture.json", capture.root.join("capture.json")),
        ("cameras.json", capture.root.join("cameras.json")),
        ("registration.json", seq.root.join("registration.json")),
        ("body_rest.obj", seq.root.join("body_rest.obj")),
        ("garment_rest.obj", seq.root.join("garment_rest.obj")),
        ("poses.json", seq.root.join("poses.json")),
    ] {
        hashes.insert(k.to_string(), sha256_file(&p)?);
    }
    let assets = capture.root.join("gt/assets.json");
    if assets.is_file() {
        let text = std::fs::read_to_string(&assets).map_err(|e| DataError::io(&assets, e))?;
        let a: BTreeMap<String, String> =
            serde_json::from_str(&text).map_err(|e| DataError::invalid(&assets, e.to_string()))?;
        hashes.extend(a.into_iter().map(|(k, v)| (format!("asset:{k}"), v)));
    }
    Ok(hashes)
}

/// The manifest's description of every frame tensor.
fn tensor_descriptions(layers: &[LayerData]) -> BTreeMap<String, String> {
    let mut tensors: BTreeMap<String, String> = layers.iter().flat_map(|l| tensor_docs(l.name)).collect();
    tensors.insert("pose".into(), "[P] f32: local joint rotations (axis-angle, rad) of the non-root joints".into());
    tensors.insert(
        "face".into(),
        "[F] f32: face keypoints in the head joint's frame minus their mean over frames, mm".into(),
    );
    tensors.insert("root_rotation".into(), "[3, 3] f32: world rotation of the root joint (row-major)".into());
    tensors.insert(
        "joint_transforms".into(),
        "[J, 3, 4] f32: LBS transforms v ↦ R_j (v − p_j) + x_j as [R | t], mm".into(),
    );
    tensors
}

/// What a geometry map holds of the vertices it was made from (the floor of any decoder that
/// reproduces maps): (vertices, Σ distance, Σ distance²) between each vertex and its reading.
fn map_floor(mapping: &UvMapping, map: &UvMap, vertices: &[Vec3]) -> [f64; 3] {
    from_uv_vec3(mapping, map).iter().zip(vertices).fold([0.0; 3], |[n, s, s2], (p, q)| {
        let d = (*p - *q).length() as f64;
        [n + 1.0, s + d, s2 + d * d]
    })
}

fn flat(v: &[Vec3]) -> Vec<f32> {
    v.iter().flat_map(|p| p.to_array()).collect()
}

fn mat_rows(m: Mat3) -> Vec<f32> {
    (0..3).flat_map(|r| m.row(r).to_array()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::Vec2;
    use geometry::uv::UvLayout;

    #[test]
    fn held_out_frames_are_the_last_fraction_or_the_named_range() {
        let opts = |fraction: f32, range: Option<&str>| DatasetOptions {
            validation_fraction: fraction,
            validation_frames: range.map(|r| r.parse().unwrap()),
            ..DatasetOptions::default()
        };
        let (train, held) = split_frames(10, &opts(0.2, None)).unwrap();
        assert_eq!((train, held), ((0..8).collect(), vec![8, 9]));
        // A segment in the middle: the frames on both sides train.
        let (train, held) = split_frames(10, &opts(0.2, Some("3..6"))).unwrap();
        assert_eq!(held, vec![3, 4, 5]);
        assert_eq!(train, vec![0, 1, 2, 6, 7, 8, 9]);
        let (train, held) = split_frames(10, &opts(0.2, Some("0..10:3"))).unwrap();
        assert_eq!((train, held), (vec![1, 2, 4, 5, 7, 8], vec![0, 3, 6, 9]));
        // Even a fraction of 1 leaves one frame to train on.
        assert_eq!(split_frames(4, &opts(1.0, None)).unwrap().0, vec![0]);
        let e = split_frames(10, &opts(0.2, Some("8..12"))).unwrap_err();
        assert!(e.contains("8..12") && e.contains("10 frames"), "{e}");
        let e = split_frames(4, &opts(0.2, Some("0..4"))).unwrap_err();
        assert!(e.contains("all 4") && e.contains("none is left"), "{e}");
    }

    /// An `n × n` vertex grid over [0.05, 0.95]² in UV (one chart), two triangles per cell.
    fn grid(n: usize) -> (Vec<[u32; 3]>, UvLayout) {
        let uvs: Vec<Vec2> = (0..n * n)
            .map(|i| Vec2::new((i % n) as f32, (i / n) as f32) * (0.9 / (n - 1) as f32) + Vec2::splat(0.05))
            .collect();
        let mut faces = Vec::new();
        for y in 0..n - 1 {
            for x in 0..n - 1 {
                let v = (y * n + x) as u32;
                let (r, d, rd) = (v + 1, v + n as u32, v + n as u32 + 1);
                faces.extend([[v, r, rd], [v, rd, d]]);
            }
        }
        (faces.clone(), UvLayout { uvs, face_uvs: faces })
    }

    fn floor_mean(n: usize, size: usize, value: impl Fn(usize, usize) -> Vec3) -> f64 {
        let (faces, layout) = grid(n);
        let mapping = UvMapping::new(&faces, n * n, &layout, size, size).unwrap();
        let vertices: Vec<Vec3> = (0..n * n).map(|i| value(i % n, i / n)).collect();
        let [count, sum, _] = map_floor(&mapping, &to_uv_vec3(&mapping, &vertices), &vertices);
        assert_eq!(count as usize, n * n);
        sum / count
    }

    #[test]
    fn the_geometry_floor_is_what_the_map_cannot_hold() {
        // A field linear over the chart is held exactly inside it (bilinear reads of linearly
        // interpolated texel centres); only the vertices on the chart's rim, which read texels up
        // to half a texel inwards, miss: at most ½ texel × the gradient (30 mm per unit UV).
        let linear = |x: usize, y: usize| Vec3::new(x as f32 * 0.3, y as f32 * 0.3, 0.0);
        let rim_bound = 0.5 / 64.0 * 30.0 * 2.0_f64.sqrt();
        assert!(floor_mean(101, 64, linear) < 0.1 * rim_bound, "{}", floor_mean(101, 64, linear));
        // ±1 mm from vertex to vertex, two vertices per texel: a 64² map cannot hold it (its reads
        // mix both signs: the error is of the order of the amplitude) …
        let checker = |x: usize, y: usize| Vec3::new(0.0, 0.0, if (x + y).is_multiple_of(2) { 1.0 } else { -1.0 });
        let coarse = floor_mean(129, 64, checker);
        assert!(coarse > 0.6, "64²: {coarse}");
        // … one with 8 texels per vertex spacing nearly does (a vertex reads texels within half a
        // texel, over which the field changes by 2 mm / 8 × ½ ≈ 0.13 mm).
        let fine = floor_mean(129, 1024, checker);
        assert!(fine < 0.2, "1024²: {fine}");
    }
}
