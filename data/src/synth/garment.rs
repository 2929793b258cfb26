//! The synthetic upper garment (ground truth): a sub-mesh of the body topology over torso and
//! arms — the body region under the MakeHuman tights' top, cut at a hem above the hips, a neckline
//! below the neck and sleeves above the wrists — shaped by the tights' surface plus a looseness.
//! Its UVs and skinning weights are the body's.

use super::config::GarmentConfig;
use crate::error::{DataError, Result};
use geometry::Vec3;
use geometry::body::BodyModel;
use geometry::mesh::{NONE, TriMesh};
use geometry::rig::SkinWeights;
use geometry::spatial::TriangleBvh;
use geometry::uv::UvLayout;
use std::path::Path;

/// OBJ group of the MakeHuman skin-tight suit.
pub const TIGHTS_GROUP: &str = "helper-tights";

#[derive(Clone, Debug)]
pub struct Garment {
    /// Rest-pose garment surface, mm.
    pub mesh: TriMesh,
    pub uv: UvLayout,
    pub weights: SkinWeights,
    /// Garment vertex → body vertex.
    pub to_body: Vec<u32>,
    /// Body vertex → garment vertex or [`NONE`].
    pub from_body: Vec<u32>,
    /// Garment face → body face.
    pub body_faces: Vec<u32>,
}

impl Garment {
    /// Per body vertex: 1 if the garment covers it, else 0 (the ground-truth clothing labels).
    pub fn body_labels(&self) -> Vec<u8> {
        self.from_body.iter().map(|&g| u8::from(g != NONE)).collect()
    }
}

/// Builds the garment for a (possibly reshaped) body.
pub fn build_garment(body: &BodyModel, cfg: &GarmentConfig, source: &Path) -> Result<Garment> {
    let tights_faces: Vec<[u32; 3]> = body
        .source
        .group(TIGHTS_GROUP)
        .ok_or_else(|| {
            DataError::invalid(source, format!("the mesh has no '{TIGHTS_GROUP}' group to shape the garment"))
        })?
        .faces
        .iter()
        .map(|&f| body.source.faces[f])
        .collect();
    let tights = TriangleBvh::new(&TriMesh::new(body.source.positions.clone(), tights_faces));
    let joint = |n: &str| {
        body.rig.index(n).ok_or_else(|| {
            DataError::invalid(source, format!("the rig has no joint '{n}' (needed to cut the garment)"))
        })
    };
    let hips_y = body.rig.rest[joint("Hips")?].y;
    let neck_y = body.rig.rest[joint("Neck")?].y;
    let (hem, neckline) = (hips_y + cfg.hem_above_hips_mm, neck_y - cfg.neckline_below_neck_mm);
    // Each side's forearm chain: vertices mostly driven by it are cut past `sleeve_end`.
    let mut sleeve: Vec<(Vec<usize>, Vec3, Vec3)> = Vec::new();
    for side in ["Left", "Right"] {
        let fore = joint(&format!("{side}ForeArm"))?;
        let hand = joint(&format!("{side}Hand"))?;
        let mut chain = vec![fore];
        let mut k = 0;
        while k < chain.len() {
            chain.extend(body.rig.children(chain[k]));
            k += 1;
        }
        sleeve.push((chain, body.rig.rest[fore], body.rig.rest[hand]));
    }
    let n = body.mesh.num_vertices();
    let closest = tights.closest_points(&body.mesh.positions);
    let mut inside: Vec<bool> = (0..n)
        .map(|v| {
            let p = body.mesh.positions[v];
            if closest[v].distance > cfg.max_tights_distance_mm || p.y < hem || p.y > neckline {
                return false;
            }
            let main = body.weights.of(v).max_by(|a, b| a.1.total_cmp(&b.1)).map(|x| x.0);
            for (chain, elbow, wrist) in &sleeve {
                if main.is_some_and(|j| chain.contains(&j)) {
                    let axis = *wrist - *elbow;
                    let t = (p - *elbow).dot(axis) / axis.length_squared();
                    return t <= cfg.sleeve_end;
                }
            }
            true
        })
        .collect();
    // Close small holes: a vertex whose whole one-ring is inside joins.
    let nb = body.mesh.neighbours();
    for _ in 0..2 {
        let add: Vec<usize> =
            (0..n).filter(|&v| !inside[v] && !nb[v].is_empty() && nb[v].iter().all(|&u| inside[u as usize])).collect();
        add.iter().for_each(|&v| inside[v] = true);
    }
    let keep = largest_component(&body.mesh, &inside);
    let sub = body.mesh.submesh_by_faces(&keep);
    if sub.mesh.faces.is_empty() {
        return Err(DataError::invalid(source, "the garment region is empty (check the garment cut settings)"));
    }
    // Shape: the tights' closest point pushed out along the body normal by the looseness, then
    // the offset field smoothed over the garment's own connectivity.
    let normals = body.mesh.vertex_normals();
    let mut offset: Vec<Vec3> = sub
        .vertex_to_parent
        .iter()
        .map(|&b| {
            let b = b as usize;
            closest[b].point + normals[b] * cfg.looseness_mm - body.mesh.positions[b]
        })
        .collect();
    let gnb = sub.mesh.neighbours();
    for _ in 0..cfg.smoothing_passes {
        offset = (0..offset.len())
            .map(|v| {
                let l = &gnb[v];
                let mean = l.iter().map(|&u| offset[u as usize]).sum::<Vec3>() / l.len().max(1) as f32;
                0.5 * offset[v] + 0.5 * mean
            })
            .collect();
    }
    let positions: Vec<Vec3> =
        sub.vertex_to_parent.iter().zip(&offset).map(|(&b, o)| body.mesh.positions[b as usize] + *o).collect();
    let uv = UvLayout {
        uvs: body.uv.uvs.clone(),
        face_uvs: sub.face_to_parent.iter().map(|&f| body.uv.face_uvs[f as usize]).collect(),
    };
    Ok(Garment {
        mesh: TriMesh::new(positions, sub.mesh.faces),
        uv,
        weights: body.weights.subset(&sub.vertex_to_parent),
        to_body: sub.vertex_to_parent,
        from_body: sub.parent_to_vertex,
        body_faces: sub.face_to_parent,
    })
}

/// Faces with all vertices flagged, restricted to the largest vertex-connected component.
fn largest_component(mesh: &TriMesh, inside: &[bool]) -> Vec<bool> {
    let faces: Vec<usize> =
        (0..mesh.faces.len()).filter(|&f| mesh.faces[f].iter().all(|&v| inside[v as usize])).collect();
    // Union-find over vertices through the kept faces.
    let mut parent: Vec<u32> = (0..mesh.num_vertices() as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for &f in &faces {
        let [a, b, c] = mesh.faces[f];
        for (x, y) in [(a, b), (b, c)] {
            let (rx, ry) = (find(&mut parent, x), find(&mut parent, y));
            if rx != ry {
                parent[rx as usize] = ry;
            }
        }
    }
    let mut count = std::collections::HashMap::<u32, usize>::new();
    for &f in &faces {
        *count.entry(find(&mut parent, mesh.faces[f][0])).or_default() += 1;
    }
    let best = count.into_iter().max_by_key(|&(r, c)| (c, std::cmp::Reverse(r))).map(|x| x.0);
    let mut keep = vec![false; mesh.faces.len()];
    for &f in &faces {
        if Some(find(&mut parent, mesh.faces[f][0])) == best {
            keep[f] = true;
        }
    }
    keep
}
