//! The kinematic body model: the MakeHuman `body` group (in millimetres) with its UVs, a rig whose
//! joint positions come from the full mesh, and the skinning weights of the body's vertices.

use crate::error::{GeometryError, Result};
use crate::mesh::TriMesh;
use crate::obj::{NO_UV, ObjMesh};
use crate::rig::{Rig, SkinWeights};
use crate::skeleton::pose_dim;
use crate::units::MM_PER_DM;
use crate::uv::UvLayout;
use std::path::Path;

/// Name of the OBJ group that holds the body surface (the rest are helpers and joint cubes).
pub const BODY_GROUP: &str = "body";

#[derive(Clone, Debug)]
pub struct BodyModel {
    /// The body surface, millimetres, rest pose.
    pub mesh: TriMesh,
    /// Its texture coordinates (separate indices: seams).
    pub uv: UvLayout,
    pub rig: Rig,
    /// Weights of `mesh`'s vertices.
    pub weights: SkinWeights,
    /// Body vertex → vertex index in the source OBJ.
    pub vertex_to_source: Vec<u32>,
    /// The whole source OBJ, scaled to millimetres (helpers, joint cubes, groups).
    pub source: ObjMesh,
}

impl BodyModel {
    /// Loads a MakeHuman-format mesh (decimetres), rig and weights. The body is the `body` group
    /// when the OBJ has one, otherwise every face.
    pub fn load(obj: &Path, rig: &Path, weights: &Path) -> Result<BodyModel> {
        Self::from_source(Self::read_source(obj)?, obj, rig, weights)
    }

    /// Reads a MakeHuman-format OBJ and converts it from decimetres to millimetres.
    pub fn read_source(obj: &Path) -> Result<ObjMesh> {
        let mut source = ObjMesh::read(obj)?;
        for p in &mut source.positions {
            *p *= MM_PER_DM;
        }
        Ok(source)
    }

    /// Builds the model from an already loaded (mm) and possibly reshaped source mesh — joint
    /// positions follow the reshaped joint cubes. `obj` only names the source in errors.
    pub fn from_source(source: ObjMesh, obj: &Path, rig: &Path, weights: &Path) -> Result<BodyModel> {
        let rig = Rig::load(rig, &source, 1.0)?;
        let all_weights = SkinWeights::load(weights, &rig, source.positions.len())?;
        let faces: Vec<usize> = match source.group(BODY_GROUP) {
            Some(g) => g.faces.clone(),
            None => (0..source.faces.len()).collect(),
        };
        if faces.iter().any(|&f| source.face_uvs[f][0] == NO_UV) {
            return Err(GeometryError::invalid(obj, "the body's faces need texture coordinates"));
        }
        let full = TriMesh::new(source.positions.clone(), source.faces.clone());
        let mut keep = vec![false; full.faces.len()];
        faces.iter().for_each(|&f| keep[f] = true);
        let sub = full.submesh_by_faces(&keep);
        let uv = UvLayout {
            uvs: source.uvs.clone(),
            face_uvs: sub.face_to_parent.iter().map(|&f| source.face_uvs[f as usize]).collect(),
        };
        let weights = all_weights.subset(&sub.vertex_to_parent);
        Ok(BodyModel { mesh: sub.mesh, uv, rig, weights, vertex_to_source: sub.vertex_to_parent, source })
    }

    /// Standing height: extent along +y (mm).
    pub fn height_mm(&self) -> f32 {
        let (lo, hi) = self.mesh.bounds();
        hi.y - lo.y
    }

    pub fn pose_dim(&self) -> usize {
        pose_dim(&self.rig)
    }
}
