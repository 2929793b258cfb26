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
//! * the inner-layer template `V^t` of stage 6 (`body_rest.obj`).

use crate::clothing::{ClothingTemplate, template_from_faces};
use data::capture::{frame_name, write_json};
use data::error::{DataError, Result};
use data::registered::RegisteredSequence;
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
}

impl SharedTemplates {
    /// Reads them from a registration folder, checked against `body` (the same body model).
    pub fn read(dir: &Path, body: &BodyModel) -> Result<SharedTemplates> {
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
        Ok(SharedTemplates {
            source: dir.to_path_buf(),
            rig: seq.rig,
            rest,
            clothing,
            inner_template: seq.body.mesh.positions,
        })
    }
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
    let out = out.into();
    let Some(first_dir) = parts.first() else {
        return Err(DataError::invalid(&out.path, "nothing to merge: no registration given"));
    };
    let inputs: Vec<&Path> = parts.iter().map(PathBuf::as_path).collect();
    // Whole or not at all, never over a folder that is not an earlier merge.
    data::staging::write_folder(&out, "merge", &inputs, |dir| merge_into(parts, first_dir, dir))
}

fn merge_into(parts: &[PathBuf], first_dir: &Path, out: &Path) -> Result<usize> {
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
    for name in [TRACKED_REST, "inner_template.obj", "register.json"] {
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
