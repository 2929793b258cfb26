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
    /// Loads a MakeHuman-format mesh (decimetres), rig and weights. The body is the OBJ's `body`
    /// group; the rig's joints sit in its `joint-*` cube groups.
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
        // The mesh's own problems first, named as the OBJ's, before the rig looks into it.
        if source.positions.is_empty() || source.faces.is_empty() {
            let (v, f) = (source.positions.len(), source.faces.len());
            return Err(GeometryError::invalid(obj, format!("{v} vertices and {f} faces: an empty or truncated OBJ")));
        }
        let faces = source
            .group(BODY_GROUP)
            .ok_or_else(|| {
                GeometryError::invalid(
                    obj,
                    format!("no '{BODY_GROUP}' group: not a MakeHuman base mesh (or truncated)"),
                )
            })?
            .faces
            .clone();
        if !source.groups.iter().any(|g| g.name.starts_with("joint-")) {
            return Err(GeometryError::invalid(
                obj,
                "no 'joint-*' groups (the rig's joints sit in them): not a MakeHuman base mesh (or truncated)",
            ));
        }
        let rig = Rig::load(rig, &source, 1.0)?;
        let all_weights = SkinWeights::load(weights, &rig, source.positions.len())?;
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

impl BodyModel {
    /// The body with every triangle split into four at its edge midpoints (vertices ×≈4), as
    /// [`BodyModel::split_edges`] with every edge. For scaling measurements of the registration
    /// (`twolayer` benches); mm.
    pub fn subdivided(&self) -> BodyModel {
        self.split_edges(&self.mesh.edges().into_iter().map(|[a, b]| (a.min(b), a.max(b))).collect())
    }

    /// The body with about twice the vertices: longest-edge bisection, conforming. Faces in
    /// order, each that has no split edge yet gets its longest one split (ties: the first), then
    /// [`BodyModel::split_edges`]; every face has one to three split edges. For scaling
    /// measurements of the registration between [`BodyModel::subdivided`]'s ×4 and the body; mm.
    pub fn bisected(&self) -> BodyModel {
        let p = &self.mesh.positions;
        let key = |a: u32, b: u32| (a.min(b), a.max(b));
        let mut split = std::collections::HashSet::new();
        for f in &self.mesh.faces {
            let edges = [0, 1, 2].map(|k| key(f[k], f[(k + 1) % 3]));
            if edges.iter().all(|e| !split.contains(e)) {
                let len = |e: &(u32, u32)| p[e.0 as usize].distance_squared(p[e.1 as usize]);
                let longest = (0..3).fold(0, |best, k| if len(&edges[k]) > len(&edges[best]) { k } else { best });
                split.insert(edges[longest]);
            }
        }
        self.split_edges(&split)
    }

    /// The body with the given edges (vertex pairs, smaller index first) split at their
    /// midpoints and every face re-triangulated to match — conforming, no T-junctions: a face
    /// with one split edge becomes two triangles, with two three (the corner between the split
    /// edges cut off, the remaining quad cut from the unsplit edge's first vertex), with three
    /// four. New vertices come after
    /// the old ones in the order faces meet them; their UVs are at the UV edge midpoints (seams
    /// kept), their skinning weights the mean of the two ends' (at most 8 influences,
    /// renormalised), their source vertex the first end's. The rig is unchanged; mm.
    pub fn split_edges(&self, split: &std::collections::HashSet<(u32, u32)>) -> BodyModel {
        let n = self.mesh.num_vertices();
        let mut positions = self.mesh.positions.clone();
        let mut ends: Vec<[u32; 2]> = (0..n as u32).map(|v| [v, v]).collect();
        let mut edge_vertex: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        let mut uvs = self.uv.uvs.clone();
        let mut uv_edge: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        let mut faces = Vec::with_capacity(self.mesh.faces.len() * 4);
        let mut face_uvs = Vec::with_capacity(self.mesh.faces.len() * 4);
        for (f, tf) in self.mesh.faces.iter().zip(&self.uv.face_uvs) {
            let mut mid = [None; 3];
            let mut mid_uv = [0u32; 3];
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                if !split.contains(&(a.min(b), a.max(b))) {
                    continue;
                }
                mid[k] = Some(*edge_vertex.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    positions.push((self.mesh.positions[a as usize] + self.mesh.positions[b as usize]) * 0.5);
                    ends.push([a, b]);
                    positions.len() as u32 - 1
                }));
                let (ta, tb) = (tf[k], tf[(k + 1) % 3]);
                mid_uv[k] = *uv_edge.entry((ta.min(tb), ta.max(tb))).or_insert_with(|| {
                    uvs.push((self.uv.uvs[ta as usize] + self.uv.uvs[tb as usize]) * 0.5);
                    uvs.len() as u32 - 1
                });
            }
            // The same cut of the face's vertices and of its UV corners.
            let cut = |v: [u32; 3], m: [u32; 3]| -> Vec<[u32; 3]> {
                match mid.map(|x| x.is_some()) {
                    [false, false, false] => vec![v],
                    [true, true, true] => {
                        let ([a, b, c], [ab, bc, ca]) = (v, m);
                        vec![[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
                    }
                    marks => {
                        let count = marks.iter().filter(|&&x| x).count();
                        // Rotate so that edge 0 is split and, with two, edge 2 is not.
                        let r = (0..3).find(|&r| marks[r] && (count == 1 || !marks[(r + 2) % 3])).unwrap();
                        let [a, b, c] = [v[r], v[(r + 1) % 3], v[(r + 2) % 3]];
                        let [ab, bc] = [m[r], m[(r + 1) % 3]];
                        if count == 1 {
                            vec![[a, ab, c], [ab, b, c]]
                        } else {
                            vec![[ab, b, bc], [a, ab, bc], [a, bc, c]]
                        }
                    }
                }
            };
            faces.extend(cut(*f, mid.map(|x| x.unwrap_or(0))));
            face_uvs.extend(cut(*tf, mid_uv));
        }
        let mut weights = SkinWeights { offsets: vec![0], joints: Vec::new(), weights: Vec::new() };
        for &[a, b] in &ends {
            let mut inf: Vec<(usize, f32)> = Vec::new();
            for (j, w) in self.weights.of(a as usize).chain(self.weights.of(b as usize)) {
                match inf.iter_mut().find(|x| x.0 == j) {
                    Some(x) => x.1 += w * 0.5,
                    None => inf.push((j, w * 0.5)),
                }
            }
            inf.sort_by(|x, y| y.1.total_cmp(&x.1).then(x.0.cmp(&y.0)));
            inf.truncate(8);
            let total: f32 = inf.iter().map(|x| x.1).sum();
            for (j, w) in inf {
                weights.joints.push(j as u16);
                weights.weights.push(w / total);
            }
            weights.offsets.push(weights.joints.len());
        }
        BodyModel {
            mesh: TriMesh::new(positions, faces),
            uv: UvLayout { uvs, face_uvs },
            rig: self.rig.clone(),
            weights,
            vertex_to_source: ends.iter().map(|e| self.vertex_to_source[e[0] as usize]).collect(),
            source: self.source.clone(),
        }
    }
}
