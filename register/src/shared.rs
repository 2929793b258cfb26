//! Splitting a long capture across machines (`twolayer register --frames`): the parts must share
//! one rig and one pair of templates, or their frames could not form one dataset (each part would
//! choose its own clothing region, hence its own garment topology). The first part estimates
//! them; every later part reads them with `--templates FIRST_PART` instead; `twolayer merge`
//! then joins the parts into one registered sequence. Lengths in mm.
//!
//! What is shared, all written by every registration:
//! * the personalised skeleton (`registration.json`'s skeleton) and rest shape
//!   (`tracked_rest.ply`) of stage 1;
//! * the clothing template of stage 3 (`garment_rest.obj`, its faces mapped to the body's by
//!   `garment_to_body`);
//! * the inner-layer template `V^t` of stage 6 (`body_rest.obj`);
//! * the rings peeled from each of the garment's boundary loops (`rims.json`), which stages
//!   4–5 decide once for a sequence (`crate::clothing::trim_rims`): a part takes the first
//!   part's, so that every part's clothing region ends at the same ring (registrations written
//!   before `rims.json` existed leave each part to decide on its own frames).

use crate::clothing::{ClothingTemplate, RimDepths, template_from_faces};
use data::capture::{frame_name, write_json};
use data::error::{DataError, Result};
use data::registered::RegisteredSequence;
use data::shard::Shard;
use data::staging::OutputPath;
use geometry::Vec3;
use geometry::body::BodyModel;
use geometry::ply::read_ply;
use geometry::rig::Rig;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// File of the personalised rest shape (stage 1) in a registration's folder.
pub const TRACKED_REST: &str = "tracked_rest.ply";

/// File of the rings peeled per boundary loop of the clothing region.
pub const RIMS: &str = "rims.json";

/// `rims.json`: per boundary loop (keyed by the joint carrying most of its skinning weight),
/// the rings peeled from it, decided with `clothing.rim_rings` = `rim_rings`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct RimsJson {
    rim_rings: usize,
    loops: Vec<RimLoop>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct RimLoop {
    joint: String,
    rings: usize,
}

/// Writes a registration's rim decision (`rims.json`) atomically.
pub fn write_rims(dir: &Path, rig: &Rig, rim_rings: usize, depths: &RimDepths) -> Result<()> {
    let loops = depths.iter().map(|(&j, &rings)| RimLoop { joint: rig.names[j].clone(), rings }).collect();
    write_json(&dir.join(RIMS), &RimsJson { rim_rings, loops })
}

/// A registration's rim decision, `None` when it has no `rims.json`; `rim_rings` is the config's,
/// which must be the one the decision was made with.
fn read_rims(dir: &Path, rig: &Rig, rim_rings: usize) -> Result<Option<RimDepths>> {
    let path = dir.join(RIMS);
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(|e| DataError::io(&path, e))?;
    let rims: RimsJson = serde_json::from_str(&text).map_err(|e| DataError::invalid(&path, e.to_string()))?;
    if rims.rim_rings != rim_rings {
        return Err(DataError::invalid(
            &path,
            format!("decided with clothing.rim_rings = {}, this registration's config has {rim_rings}", rims.rim_rings),
        ));
    }
    let mut depths = RimDepths::new();
    for l in rims.loops {
        let j = rig
            .index(&l.joint)
            .ok_or_else(|| DataError::invalid(&path, format!("no joint '{}' in the rig", l.joint)))?;
        depths.insert(j, l.rings);
    }
    Ok(Some(depths))
}

/// Positions read back from an OBJ are rounded to 0.1 µm: templates within this are the same.
const SAME_MM: f32 = 1e-3;

/// The templates another registration of the same capture estimated.
#[derive(Clone, Debug)]
pub struct SharedTemplates {
    /// The registration they come from.
    pub source: PathBuf,
    pub rig: Rig,
    /// Stage 1's personalised rest shape (body topology).
    pub rest: Vec<Vec3>,
    pub clothing: ClothingTemplate,
    /// `V^t` (body topology, rest pose).
    pub inner_template: Vec<Vec3>,
    /// The rings peeled per boundary loop (`None`: a registration without `rims.json`).
    pub rim_depths: Option<RimDepths>,
}

impl SharedTemplates {
    /// Reads them from a registration folder, checked against `body` (the same body model);
    /// `rim_rings` is the registering config's `clothing.rim_rings`.
    pub fn read(dir: &Path, body: &BodyModel, rim_rings: usize) -> Result<SharedTemplates> {
        let seq = RegisteredSequence::open_header(dir)?;
        let reg_json = dir.join("registration.json");
        let n = body.mesh.num_vertices();
        if seq.body.mesh.num_vertices() != n || seq.body.mesh.faces != body.mesh.faces {
            return Err(DataError::invalid(
                &dir.join("body_rest.obj"),
                format!("not the body model's topology ({} vertices, the model has {n})", seq.body.mesh.num_vertices()),
            ));
        }
        if seq.rig.names != body.rig.names || seq.rig.parents != body.rig.parents {
            return Err(DataError::invalid(&reg_json, "the skeleton's joints are not the body rig's"));
        }
        let rest_path = dir.join(TRACKED_REST);
        let rest = read_ply(&rest_path)?.positions;
        if rest.len() != n {
            return Err(DataError::invalid(&rest_path, format!("{} vertices, the body model has {n}", rest.len())));
        }
        // The clothing template: its faces as body faces, rebuilt exactly as stage 3 built it.
        let garment_obj = dir.join("garment_rest.obj");
        let g = &seq.garment.mesh;
        if seq.garment_to_body.len() != g.num_vertices() || seq.garment_to_body.iter().any(|&b| b as usize >= n) {
            return Err(DataError::invalid(&reg_json, "garment_to_body does not map the garment template's vertices"));
        }
        let key = |f: [u32; 3]| {
            let mut k = f;
            k.sort_unstable();
            k
        };
        let body_face: HashMap<[u32; 3], usize> =
            body.mesh.faces.iter().enumerate().map(|(i, f)| (key(*f), i)).collect();
        let mut keep = vec![false; body.mesh.faces.len()];
        for f in &g.faces {
            let b = key(f.map(|v| seq.garment_to_body[v as usize]));
            match body_face.get(&b) {
                Some(&i) => keep[i] = true,
                None => {
                    return Err(DataError::invalid(&garment_obj, format!("face {f:?} is not a face of the body")));
                }
            }
        }
        let mut surface = rest.clone();
        for (t, &b) in seq.garment_to_body.iter().enumerate() {
            surface[b as usize] = g.positions[t];
        }
        let clothing = template_from_faces(&surface, &body.mesh.faces, &body.uv, &body.weights, &keep);
        if clothing.to_body != seq.garment_to_body || clothing.mesh.faces != g.faces {
            return Err(DataError::invalid(
                &garment_obj,
                "the garment template is not a clothing region of the body in stage 3's order",
            ));
        }
        let rim_depths = read_rims(dir, &seq.rig, rim_rings)?;
        Ok(SharedTemplates {
            source: dir.to_path_buf(),
            rim_depths,
            rig: seq.rig,
            rest,
            clothing,
            inner_template: seq.body.mesh.positions,
        })
    }
}

/// The frames shard `shard` of the registered `frames` takes (`twolayer register --shard`): a
/// contiguous block ([`Shard::block`]) of the pose tracking's chains
/// (`tracking.chain_frames`, [`crate::tracking::chain_starts`]), or of single frames when
/// `chain_frames` is 0; so with chains, every shard starts where the unsplit registration
/// starts a chain. An error when there are fewer chains than shards.
pub fn shard_frames(frames: &[usize], chain_frames: usize, shard: Shard) -> std::result::Result<Vec<usize>, String> {
    let starts = crate::tracking::chain_starts(frames, chain_frames);
    let mut parts: Vec<Vec<usize>> = Vec::new();
    for (i, &f) in frames.iter().enumerate() {
        match parts.last_mut() {
            Some(p) if !(starts[i] || chain_frames == 0) => p.push(f),
            _ => parts.push(vec![f]),
        }
    }
    let what = if chain_frames == 0 { "frames".to_string() } else { format!("chains of {chain_frames} frames") };
    if parts.len() < shard.count {
        return Err(format!("--shard {shard}: {} shards for {} {what}", shard.count, parts.len()));
    }
    Ok(parts[shard.block(parts.len())].concat())
}

/// How a merged sequence was put together (`merge.json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct MergeRecord {
    pub parts: Vec<MergedPart>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct MergedPart {
    pub path: PathBuf,
    /// Its frames' capture frames.
    pub capture_frames: Vec<usize>,
    /// First frame of the part in the merged sequence.
    pub first_frame: usize,
}

/// Joins registrations of parts of one capture that share their templates (the later ones
/// registered with `--templates`, or shards of `twolayer align`) into one registered sequence
/// in `out`, parts ordered by their first capture frame: frames, poses, tracked surfaces and
/// labels; the templates once. Returns the frame count.
pub fn merge(parts: &[PathBuf], out: impl Into<OutputPath>) -> Result<usize> {
    merge_with(parts, out, |_| Ok(()))
}

/// [`merge`], with `extra` writing more files into the merged folder before it is put in place.
pub fn merge_with(
    parts: &[PathBuf],
    out: impl Into<OutputPath>,
    extra: impl FnOnce(&Path) -> Result<()>,
) -> Result<usize> {
    let out = out.into();
    let Some(first_dir) = parts.first() else {
        return Err(DataError::invalid(&out.path, "nothing to merge: no registration given"));
    };
    let inputs: Vec<&Path> = parts.iter().map(PathBuf::as_path).collect();
    // Whole or not at all, never over a folder that is not an earlier merge.
    data::staging::write_folder(&out, "merge", &inputs, |dir| {
        let n = merge_into(parts, first_dir, dir)?;
        extra(dir)?;
        Ok(n)
    })
}

fn merge_into(parts: &[PathBuf], first_dir: &Path, out: &Path) -> Result<usize> {
    data::shard::check_shards(parts)?;
    let first = RegisteredSequence::open(first_dir)?;
    let mut seqs = vec![first.clone()];
    for dir in &parts[1..] {
        let s = RegisteredSequence::open(dir)?;
        same_templates(&first, &s, dir)?;
        seqs.push(s);
    }
    let mut order: Vec<usize> = (0..parts.len()).collect();
    order.sort_by_key(|&i| seqs[i].capture_frames.iter().min().copied().unwrap_or(usize::MAX));
    let parts: Vec<PathBuf> = order.iter().map(|&i| parts[i].clone()).collect();
    let seqs: Vec<RegisteredSequence> = order.iter().map(|&i| seqs[i].clone()).collect();
    let mut seen: HashMap<usize, &Path> = HashMap::new();
    for (s, dir) in seqs.iter().zip(parts.iter().map(PathBuf::as_path)) {
        for &f in &s.capture_frames {
            if let Some(other) = seen.insert(f, dir) {
                return Err(DataError::invalid(
                    dir,
                    format!("capture frame {f} is registered here and in {}", other.display()),
                ));
            }
        }
    }
    let mut merged = first.clone();
    merged.root = out.to_path_buf();
    merged.poses = seqs.iter().flat_map(|s| s.poses.iter().cloned()).collect();
    merged.capture_frames = seqs.iter().flat_map(|s| s.capture_frames.iter().copied()).collect();
    merged.write_header(out)?;
    let mut record = MergeRecord { parts: Vec::new() };
    let mut next = 0;
    for (s, dir) in seqs.iter().zip(parts) {
        for i in 0..s.num_frames() {
            let [body, garment] = s.frame_meshes(i)?;
            RegisteredSequence::write_frame(out, next + i, &body, &garment)?;
            for (sub, ext) in [("tracked", "ply"), ("labels", "json")] {
                let name = |f: usize| format!("{}.{ext}", frame_name(f));
                copy_if_present(&dir.join(sub).join(name(i)), &out.join(sub).join(name(next + i)))?;
            }
        }
        record.parts.push(MergedPart {
            path: dir.clone(),
            capture_frames: s.capture_frames.clone(),
            first_frame: next,
        });
        next += s.num_frames();
    }
    for name in [TRACKED_REST, RIMS, "inner_template.obj", "register.json"] {
        copy_if_present(&first_dir.join(name), &out.join(name))?;
    }
    write_json(&out.join("merge.json"), &record)?;
    Ok(next)
}

/// Copies `from` to `to` atomically when `from` exists.
fn copy_if_present(from: &Path, to: &Path) -> Result<()> {
    if from.is_file() {
        let bytes = std::fs::read(from).map_err(|e| DataError::io(from, e))?;
        geometry::io::write_atomic(to, &bytes)?;
    }
    Ok(())
}

/// An error naming what differs when `b` (in `dir`) does not share `a`'s templates.
fn same_templates(a: &RegisteredSequence, b: &RegisteredSequence, dir: &Path) -> Result<()> {
    let close =
        |x: &[Vec3], y: &[Vec3]| x.len() == y.len() && x.iter().zip(y).all(|(p, q)| (*p - *q).length() <= SAME_MM);
    let differs = if a.rig.names != b.rig.names || a.rig.parents != b.rig.parents || !close(&a.rig.rest, &b.rig.rest) {
        Some("skeleton")
    } else if a.body.mesh.faces != b.body.mesh.faces || !close(&a.body.mesh.positions, &b.body.mesh.positions) {
        Some("inner-layer template (body_rest.obj)")
    } else if a.garment.mesh.faces != b.garment.mesh.faces
        || a.garment_to_body != b.garment_to_body
        || !close(&a.garment.mesh.positions, &b.garment.mesh.positions)
    {
        Some("clothing template (garment_rest.obj)")
    } else {
        None
    };
    match differs {
        Some(what) => Err(DataError::invalid(
            dir,
            format!(
                "its {what} differs from {}'s: register every part after the first with --templates {}",
                a.root.display(),
                a.root.display()
            ),
        )),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_take_whole_chains_or_single_frames() {
        let frames: Vec<usize> = (10..20).collect();
        let s = |index, count| Shard { index, count };
        // Chains of 4 capture frames: 10–11, 12–15, 16–19; three shards take one each.
        assert_eq!(shard_frames(&frames, 4, s(1, 3)).unwrap(), vec![10, 11]);
        assert_eq!(shard_frames(&frames, 4, s(2, 3)).unwrap(), vec![12, 13, 14, 15]);
        assert_eq!(shard_frames(&frames, 4, s(1, 2)).unwrap(), vec![10, 11]);
        assert_eq!(shard_frames(&frames, 4, s(2, 2)).unwrap(), (12..20).collect::<Vec<_>>());
        let e = shard_frames(&frames, 4, s(1, 4)).unwrap_err();
        assert!(e.contains("4 shards for 3 chains of 4 frames"), "{e}");
        // Without chains, blocks of frames; every frame in one shard.
        let all: Vec<usize> = (1..=3).flat_map(|i| shard_frames(&frames, 0, s(i, 3)).unwrap()).collect();
        assert_eq!(all, frames);
        assert_eq!(shard_frames(&frames, 0, s(1, 3)).unwrap(), vec![10, 11, 12]);
        assert!(shard_frames(&frames, 0, s(1, 11)).unwrap_err().contains("11 shards for 10 frames"));
    }
}
