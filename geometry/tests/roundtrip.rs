//! Write → read round trips of the mesh writers over random meshes (proptest): OBJ (positions to
//! the written 10⁻⁴ mm, UVs to 10⁻⁶), binary PLY (bit for bit), GLB (every frame's positions,
//! base + morph target, in metres).

use geometry::gltf::{Glb, GltfLayer, glb_bytes};
use geometry::obj::{ObjMesh, write_obj};
use geometry::ply::{PlyData, read_ply, write_ply};
use geometry::uv::UvLayout;
use geometry::{Vec2, Vec3};
use proptest::prelude::*;
use std::path::Path;

/// A mesh of 3–40 vertices within ±2 m (mm), 1–60 triangles, with a UV layout of its own size.
fn meshes() -> impl Strategy<Value = (Vec<Vec3>, Vec<[u32; 3]>, Vec<Vec2>, Vec<[u32; 3]>)> {
    (3usize..40, 1usize..60, 1usize..30).prop_flat_map(|(n, f, t)| {
        let p = prop::collection::vec(prop::array::uniform3(-2000.0f32..2000.0), n);
        let faces = prop::collection::vec(prop::array::uniform3(0..n as u32), f);
        let uvs = prop::collection::vec(prop::array::uniform2(0.0f32..1.0), t);
        let face_uvs = prop::collection::vec(prop::array::uniform3(0..t as u32), f);
        (p, faces, uvs, face_uvs).prop_map(|(p, faces, uvs, face_uvs)| {
            (
                p.into_iter().map(Vec3::from_array).collect(),
                faces,
                uvs.into_iter().map(Vec2::from_array).collect(),
                face_uvs,
            )
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn obj_round_trips((p, faces, uvs, face_uvs) in meshes(), with_uv in any::<bool>()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.obj");
        let uv = with_uv.then_some((uvs.as_slice(), face_uvs.as_slice()));
        write_obj(&path, &p, &faces, uv).unwrap();
        let back = ObjMesh::read(&path).unwrap();
        prop_assert_eq!(back.positions.len(), p.len());
        for (a, b) in back.positions.iter().zip(&p) {
            prop_assert!((*a - *b).abs().max_element() <= 2e-4, "{a} vs {b}");
        }
        prop_assert_eq!(&back.faces, &faces);
        if with_uv {
            prop_assert_eq!(&back.face_uvs, &face_uvs);
            for (a, b) in back.uvs.iter().zip(&uvs) {
                prop_assert!((*a - *b).abs().max_element() <= 1e-6, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn binary_ply_round_trips_bit_for_bit((p, faces, _, _) in meshes(), normals in any::<bool>()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.ply");
        let n: Vec<Vec3> = p.iter().map(|v| v.normalize_or_zero()).collect();
        write_ply(&path, &p, normals.then_some(n.as_slice()), &faces).unwrap();
        let back = read_ply(&path).unwrap();
        prop_assert_eq!(back, PlyData { positions: p.clone(), normals: normals.then_some(n), faces });
    }

    #[test]
    fn glb_round_trips_every_frame((p, faces, uvs, face_uvs) in meshes(), frames in 1usize..4, shift in -50.0f32..50.0) {
        let uv = UvLayout { uvs, face_uvs: face_uvs.clone() };
        let clip: Vec<Vec<Vec3>> = (0..frames).map(|i| p.iter().map(|&v| v + Vec3::splat(shift * i as f32)).collect()).collect();
        let png = [0u8; 4];
        let layer = GltfLayer { name: "body", faces: &faces, uv: &uv, frames: &clip, texture_png: &png, double_sided: false };
        let bytes = glb_bytes(&[layer], 30.0).unwrap();
        let glb = Glb::parse(&bytes, Path::new("m.glb")).unwrap();
        let prim = &glb.json["meshes"][0]["primitives"][0];
        let base = glb.floats(prim["attributes"]["POSITION"].as_u64().unwrap() as usize);
        let corners = base.len() / 3;
        // The indices name the corners; each corner is one (vertex, uv) pair of a face.
        let idx = prim["indices"].as_u64().unwrap() as usize;
        let view = &glb.json["bufferViews"][glb.json["accessors"][idx]["bufferView"].as_u64().unwrap() as usize];
        let start = view["byteOffset"].as_u64().unwrap_or(0) as usize;
        let tris: Vec<u32> = glb.bin[start..start + 12 * faces.len()].chunks(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
        for (i, frame) in clip.iter().enumerate() {
            let pos: Vec<f32> = match i {
                0 => base.clone(),
                _ => {
                    let t = prim["targets"][i - 1]["POSITION"].as_u64().unwrap() as usize;
                    glb.floats(t).iter().zip(&base).map(|(d, b)| b + d).collect()
                }
            };
            prop_assert_eq!(pos.len(), 3 * corners);
            for (f, face) in faces.iter().enumerate() {
                for k in 0..3 {
                    let c = tris[3 * f + k] as usize;
                    let want = frame[face[k] as usize] * 1e-3; // mm → metres at the glTF boundary
                    let got = Vec3::new(pos[3 * c], pos[3 * c + 1], pos[3 * c + 2]);
                    prop_assert!((got - want).abs().max_element() <= 1e-6, "frame {i} face {f}: {got} vs {want}");
                }
            }
        }
    }
}
