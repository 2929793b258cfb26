//! A layer's topology as the renderer needs it: triangles, the UV coordinate of each triangle
//! corner (UV seams have separate indices), and each triangle's neighbour across each edge (for
//! the silhouette test of the antialiasing, [`super::visibility`](mod@super::visibility)).

use geometry::Vec2;
use geometry::uv::UvLayout;
use std::collections::HashMap;

/// Marks an edge with no neighbouring triangle (a boundary: hem, cuff, collar).
pub const NO_NEIGHBOUR: u32 = u32::MAX;

/// A layer's triangles, corner UVs and edge neighbours, as the renderer needs them.
#[derive(Clone, Debug)]
pub struct RenderMesh {
    /// Vertices `V` of the layer.
    pub num_vertices: usize,
    /// Triangles as vertex indices.
    pub faces: Vec<[u32; 3]>,
    /// Per face, the UV of corners 0, 1, 2 (u right, v up; [`geometry::uv`]'s convention).
    pub corner_uvs: Vec<[Vec2; 3]>,
    /// Per face and edge `k` (the edge opposite corner `k`: corners `k + 1`, `k + 2`), the other
    /// face sharing that edge, or [`NO_NEIGHBOUR`].
    pub neighbours: Vec<[u32; 3]>,
}

impl RenderMesh {
    /// Panics when `uv` does not have one UV triangle per face, or an index is out of range.
    pub fn new(num_vertices: usize, faces: &[[u32; 3]], uv: &UvLayout) -> RenderMesh {
        assert_eq!(
            uv.face_uvs.len(),
            faces.len(),
            "RenderMesh: {} UV triangles for {} faces",
            uv.face_uvs.len(),
            faces.len()
        );
        assert!(
            faces.iter().flatten().all(|&v| (v as usize) < num_vertices),
            "RenderMesh: a face indexes past {num_vertices} vertices"
        );
        let corner_uvs = uv.face_uvs.iter().map(|t| t.map(|i| uv.uvs[i as usize])).collect();
        let mut edges: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
        for (fi, f) in faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (f[(k + 1) % 3], f[(k + 2) % 3]);
                edges.entry((a.min(b), a.max(b))).or_default().push(fi as u32);
            }
        }
        let neighbours = faces
            .iter()
            .enumerate()
            .map(|(fi, f)| {
                [0, 1, 2].map(|k| {
                    let (a, b) = (f[(k + 1) % 3], f[(k + 2) % 3]);
                    edges[&(a.min(b), a.max(b))].iter().copied().find(|&g| g != fi as u32).unwrap_or(NO_NEIGHBOUR)
                })
            })
            .collect();
        RenderMesh { num_vertices, faces: faces.to_vec(), corner_uvs, neighbours }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_of_a_split_quad() {
        let faces = [[0, 1, 2], [0, 2, 3]];
        let uv = UvLayout { uvs: vec![Vec2::ZERO, Vec2::X, Vec2::ONE, Vec2::Y], face_uvs: vec![[0, 1, 2], [0, 2, 3]] };
        let m = RenderMesh::new(4, &faces, &uv);
        // Face 0's edge opposite corner 1 is (2, 0), shared with face 1 (its edge opposite corner 2).
        assert_eq!(m.neighbours[0], [NO_NEIGHBOUR, 1, NO_NEIGHBOUR]);
        assert_eq!(m.neighbours[1], [NO_NEIGHBOUR, NO_NEIGHBOUR, 0]);
        assert_eq!(m.corner_uvs[1], [Vec2::ZERO, Vec2::ONE, Vec2::Y]);
    }
}
