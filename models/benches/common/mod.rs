//! What the benches share: the real MakeHuman body and an upper-body clothing sub-mesh of it
//! (the vertices skinned mostly to the torso and upper arms), with the body's UVs and weights.

use geometry::body::BodyModel;
use geometry::uv::UvLayout;
use std::path::Path;

pub struct Assets {
    pub body: BodyModel,
    pub clothing: (geometry::mesh::SubMesh, geometry::rig::SkinWeights, UvLayout),
}

pub fn assets() -> Assets {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/assets/makehuman");
    let body = BodyModel::load(
        &root.join("base.obj"),
        &root.join("rigs/rig.cmu_mb.json"),
        &root.join("rigs/weights.cmu_mb.json"),
    )
    .expect("body assets");
    let upper = ["LowerBack", "Spine", "Spine1", "LeftShoulder", "RightShoulder", "LeftArm", "RightArm"];
    let joints: Vec<usize> = upper.iter().map(|n| body.rig.index(n).unwrap()).collect();
    let keep: Vec<bool> = (0..body.mesh.num_vertices())
        .map(|v| body.weights.of(v).filter(|(j, _)| joints.contains(j)).map(|(_, w)| w).sum::<f32>() > 0.5)
        .collect();
    let sub = body.mesh.submesh_by_vertices(&keep);
    let weights = body.weights.subset(&sub.vertex_to_parent);
    let layout = UvLayout {
        uvs: body.uv.uvs.clone(),
        face_uvs: sub.face_to_parent.iter().map(|&f| body.uv.face_uvs[f as usize]).collect(),
    };
    Assets { body, clothing: (sub, weights, layout) }
}
