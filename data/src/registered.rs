//! Registered two-layer meshes per frame — what registration (supplementary §1) produces and the
//! UV dataset consumes. A synthetic capture's `gt/` folder uses the same layout, so the dataset
//! can be built from ground truth or from registration alike.
//!
//! ```text
//! REGISTERED/
//!   registration.json   units, skeleton (names, parents, rest joints mm), body skinning weights,
//!                       garment_to_body, frame count, capture_frames (capture frame of each
//!                       registered frame; absent: the identity)
//!   body_rest.obj       inner-layer template in rest pose (topology + UVs), mm
//!   garment_rest.obj    clothing template in rest pose (topology + UVs), mm
//!   poses.json          per frame: root translation (mm) + local axis-angle rotations
//!   body/<frame>.ply    posed inner layer (body topology), mm
//!   garment/<frame>.ply posed clothing layer (garment topology), mm
//!   tracked/<frame>.ply posed single-layer surface (body topology), mm: a registration's stage 1,
//!                       what a single-layer dataset is built from (absent in a capture's `gt/`)
//! ```

use crate::capture::{frame_name, read_json, write_json};
use crate::error::{DataError, Result};
use geometry::Vec3;
use geometry::mesh::TriMesh;
use geometry::obj::{ObjMesh, write_obj};
use geometry::ply::{read_ply, write_ply};
use geometry::rig::{Rig, SkinWeights};
use geometry::skeleton::Pose;
use geometry::uv::UvLayout;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Skeleton {
    pub names: Vec<String>,
    pub parents: Vec<Option<usize>>,
    pub rest: Vec<[f32; 3]>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct WeightsJson {
    offsets: Vec<usize>,
    joints: Vec<u16>,
    weights: Vec<f32>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct RegistrationJson {
    units: String,
    num_frames: usize,
    skeleton: Skeleton,
    body_weights: WeightsJson,
    garment_to_body: Vec<u32>,
    /// Capture frame of each registered frame; absent: the identity (frame i is capture frame i).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    capture_frames: Option<Vec<usize>>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct PosesJson {
    units: String,
    poses: Vec<Pose>,
}

/// A template mesh: rest-pose positions (mm), faces and UVs.
#[derive(Clone, Debug)]
pub struct Template {
    pub mesh: TriMesh,
    pub uv: UvLayout,
}

/// The two-layer templates, rig and poses of a registered sequence; per-frame meshes on demand.
#[derive(Clone, Debug)]
pub struct RegisteredSequence {
    pub root: PathBuf,
    pub rig: Rig,
    pub body: Template,
    pub body_weights: SkinWeights,
    pub garment: Template,
    pub garment_weights: SkinWeights,
    pub garment_to_body: Vec<u32>,
    pub poses: Vec<Pose>,
    /// Capture frame of each registered frame (`--frames` registers part of a capture).
    pub capture_frames: Vec<usize>,
}

fn read_template(path: &Path) -> Result<Template> {
    let obj = ObjMesh::read(path)?;
    if !obj.has_uvs() {
        return Err(DataError::invalid(path, "a template needs texture coordinates on every face"));
    }
    Ok(Template { mesh: TriMesh::new(obj.positions, obj.faces), uv: UvLayout { uvs: obj.uvs, face_uvs: obj.face_uvs } })
}

impl RegisteredSequence {
    pub fn num_frames(&self) -> usize {
        self.poses.len()
    }

    pub fn body_path(root: &Path, frame: usize) -> PathBuf {
        root.join("body").join(format!("{}.ply", frame_name(frame)))
    }

    pub fn garment_path(root: &Path, frame: usize) -> PathBuf {
        root.join("garment").join(format!("{}.ply", frame_name(frame)))
    }

    pub fn tracked_path(root: &Path, frame: usize) -> PathBuf {
        root.join("tracked").join(format!("{}.ply", frame_name(frame)))
    }

    /// Writes the frame-independent part (templates, rig, weights, poses, capture frames).
    pub fn write_header(&self, root: &Path) -> Result<()> {
        if self.capture_frames.len() != self.poses.len() {
            return Err(DataError::invalid(
                root,
                format!("{} capture frames for {} poses", self.capture_frames.len(), self.poses.len()),
            ));
        }
        let reg = RegistrationJson {
            units: "mm".into(),
            num_frames: self.poses.len(),
            skeleton: Skeleton {
                names: self.rig.names.clone(),
                parents: self.rig.parents.clone(),
                rest: self.rig.rest.iter().map(|p| p.to_array()).collect(),
            },
            body_weights: WeightsJson {
                offsets: self.body_weights.offsets.clone(),
                joints: self.body_weights.joints.clone(),
                weights: self.body_weights.weights.clone(),
            },
            garment_to_body: self.garment_to_body.clone(),
            capture_frames: Some(self.capture_frames.clone()),
        };
        write_json(&root.join("registration.json"), &reg)?;
        write_json(&root.join("poses.json"), &PosesJson { units: "mm".into(), poses: self.poses.clone() })?;
        for (name, t) in [("body_rest.obj", &self.body), ("garment_rest.obj", &self.garment)] {
            write_obj(&root.join(name), &t.mesh.positions, &t.mesh.faces, Some((&t.uv.uvs, &t.uv.face_uvs)))?;
        }
        Ok(())
    }

    /// Writes one frame's posed layers.
    pub fn write_frame(root: &Path, frame: usize, body: &TriMesh, garment: &TriMesh) -> Result<()> {
        write_ply(&Self::body_path(root, frame), &body.positions, None, &body.faces)?;
        write_ply(&Self::garment_path(root, frame), &garment.positions, None, &garment.faces)?;
        Ok(())
    }

    /// Opens and validates a registered sequence (every frame's files present).
    pub fn open(root: &Path) -> Result<RegisteredSequence> {
        let seq = Self::open_header(root)?;
        for f in 0..seq.num_frames() {
            for p in [Self::body_path(root, f), Self::garment_path(root, f)] {
                if !p.is_file() {
                    return Err(DataError::invalid(
                        &p,
                        format!("frame gap: frame {} of {} is missing", frame_name(f), seq.num_frames()),
                    ));
                }
            }
        }
        Ok(seq)
    }

    /// Opens the frame-independent part only (templates, rig, weights, poses).
    pub fn open_header(root: &Path) -> Result<RegisteredSequence> {
        let reg_path = root.join("registration.json");
        let reg: RegistrationJson = read_json(&reg_path)?;
        if reg.units != "mm" {
            return Err(DataError::invalid(&reg_path, format!("units are '{}', expected mm", reg.units)));
        }
        let s = &reg.skeleton;
        if s.names.len() != s.parents.len() || s.names.len() != s.rest.len() || s.names.is_empty() {
            return Err(DataError::invalid(&reg_path, "skeleton names, parents and rest differ in length"));
        }
        if s.parents.iter().enumerate().any(|(j, p)| p.is_some_and(|p| p >= j)) {
            return Err(DataError::invalid(&reg_path, "skeleton joints must list parents before children"));
        }
        let rig = Rig {
            names: s.names.clone(),
            parents: s.parents.clone(),
            rest: s.rest.iter().map(|p| Vec3::from_array(*p)).collect(),
        };
        let w = reg.body_weights;
        let body_weights = SkinWeights { offsets: w.offsets, joints: w.joints, weights: w.weights };
        let body = read_template(&root.join("body_rest.obj"))?;
        let garment = read_template(&root.join("garment_rest.obj"))?;
        let nb = body.mesh.num_vertices();
        if body_weights.offsets.len() != nb + 1
            || body_weights.offsets.first() != Some(&0)
            || body_weights.offsets.windows(2).any(|w| w[0] > w[1])
            || body_weights.offsets.last() != Some(&body_weights.joints.len())
            || body_weights.weights.iter().any(|w| !w.is_finite() || *w < 0.0)
            || body_weights.joints.len() != body_weights.weights.len()
            || body_weights.joints.iter().any(|&j| j as usize >= rig.len())
        {
            return Err(DataError::invalid(
                &reg_path,
                format!("body_weights do not fit a {nb}-vertex body and {} joints", rig.len()),
            ));
        }
        if reg.garment_to_body.len() != garment.mesh.num_vertices()
            || reg.garment_to_body.iter().any(|&b| b as usize >= nb)
        {
            return Err(DataError::invalid(
                &reg_path,
                "garment_to_body does not map the garment template onto the body",
            ));
        }
        let poses_path = root.join("poses.json");
        let poses: PosesJson = read_json(&poses_path)?;
        if poses.poses.len() != reg.num_frames {
            return Err(DataError::invalid(
                &poses_path,
                format!("{} poses for {} frames", poses.poses.len(), reg.num_frames),
            ));
        }
        if let Some(i) = poses.poses.iter().position(|p| p.rotations.len() != rig.len()) {
            return Err(DataError::invalid(
                &poses_path,
                format!("pose {i} has {} joints, the skeleton {}", poses.poses[i].rotations.len(), rig.len()),
            ));
        }
        let capture_frames = reg.capture_frames.unwrap_or_else(|| (0..reg.num_frames).collect());
        if capture_frames.len() != reg.num_frames {
            return Err(DataError::invalid(
                &reg_path,
                format!("{} capture_frames for {} frames", capture_frames.len(), reg.num_frames),
            ));
        }
        let garment_weights = body_weights.subset(&reg.garment_to_body);
        Ok(RegisteredSequence {
            root: root.to_path_buf(),
            rig,
            body,
            body_weights,
            garment,
            garment_weights,
            garment_to_body: reg.garment_to_body,
            poses: poses.poses,
            capture_frames,
        })
    }

    /// Posed inner layer of a frame (mm).
    pub fn body_vertices(&self, frame: usize) -> Result<Vec<Vec3>> {
        self.read_layer(&Self::body_path(&self.root, frame), self.body.mesh.num_vertices())
    }

    /// Posed clothing layer of a frame (mm).
    pub fn garment_vertices(&self, frame: usize) -> Result<Vec<Vec3>> {
        self.read_layer(&Self::garment_path(&self.root, frame), self.garment.mesh.num_vertices())
    }

    /// The tracked single-layer surface of a frame (mm; body topology): a registration's stage 1.
    pub fn tracked_vertices(&self, frame: usize) -> Result<Vec<Vec3>> {
        let path = Self::tracked_path(&self.root, frame);
        if !path.is_file() {
            return Err(DataError::invalid(
                &path,
                "no tracked single-layer surface (a single-layer dataset needs a registration's tracked/ folder, which a capture's gt/ does not have)",
            ));
        }
        self.read_layer(&path, self.body.mesh.num_vertices())
    }

    /// Both posed layers of a frame as meshes (mm): `[body, garment]`.
    pub fn frame_meshes(&self, frame: usize) -> Result<[TriMesh; 2]> {
        Ok([
            TriMesh::new(self.body_vertices(frame)?, self.body.mesh.faces.clone()),
            TriMesh::new(self.garment_vertices(frame)?, self.garment.mesh.faces.clone()),
        ])
    }

    fn read_layer(&self, path: &Path, n: usize) -> Result<Vec<Vec3>> {
        let d = read_ply(path)?;
        if d.positions.len() != n {
            return Err(DataError::invalid(path, format!("{} vertices, the template has {n}", d.positions.len())));
        }
        Ok(d.positions)
    }
}
