//! A test mesh: an open tube about the x axis, faces oriented outward.

use geometry::mesh::TriMesh;
use glam::Vec3;

/// `rings` rings of `around` vertices, `spacing` mm apart from x = `x0`, on the cylinder of
/// `radius` about the x axis (vertex `r · around + a` is ring `r`'s `a`-th).
pub fn tube(radius: f32, x0: f32, spacing: f32, rings: u32, around: u32) -> TriMesh {
    let m = around;
    let v = |r: u32, a: u32| r * m + a % m;
    let positions = (0..rings)
        .flat_map(|r| {
            (0..m).map(move |a| {
                let t = a as f32 / m as f32 * std::f32::consts::TAU;
                Vec3::new(x0 + spacing * r as f32, radius * t.cos(), radius * t.sin())
            })
        })
        .collect();
    let faces = (0..rings - 1)
        .flat_map(|r| {
            (0..m).flat_map(move |a| [[v(r, a), v(r, a + 1), v(r + 1, a)], [v(r, a + 1), v(r + 1, a + 1), v(r + 1, a)]])
        })
        .collect();
    let mut mesh = TriMesh::new(positions, faces);
    let p = mesh.positions[(m + 1) as usize];
    if mesh.vertex_normals()[(m + 1) as usize].dot(Vec3::new(0.0, p.y, p.z)) < 0.0 {
        mesh.faces.iter_mut().for_each(|f| f.swap(1, 2));
    }
    mesh
}
