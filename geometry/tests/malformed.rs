//! Bad input gives a clear error naming the file and the problem, never a panic.

mod common;

use common::asset;
use geometry::body::BodyModel;
use geometry::obj::ObjMesh;
use geometry::rig::{Rig, SkinWeights};
use std::path::Path;

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn missing_file_is_named() {
    let e = ObjMesh::read(Path::new("/nonexistent/body.obj")).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/body.obj") && e.contains("No such file"), "{e}");
    let e = BodyModel::load(&asset("makehuman/base.obj"), Path::new("/nope/rig.json"), Path::new("/nope/w.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nope/rig.json"), "{e}");
}

#[test]
fn an_empty_truncated_or_groupless_body_obj_is_named_as_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let (rig, weights) = (asset("makehuman/rigs/rig.cmu_mb.json"), asset("makehuman/rigs/weights.cmu_mb.json"));
    let base = std::fs::read_to_string(asset("makehuman/base.obj")).unwrap();
    let load = |name: &str, text: &str| {
        let p = write(dir.path(), name, text);
        let e = BodyModel::load(&p, &rig, &weights).unwrap_err().to_string();
        assert!(e.contains(&p.display().to_string()), "{name}: {e}");
        e
    };
    assert!(load("empty.obj", "").contains("0 vertices and 0 faces"));
    // Cut inside the vertex list, and just after the body's faces (before the joint cubes).
    let cut = base[..base.len() / 3].rfind('\n').unwrap() + 1;
    assert!(load("cut.obj", &base[..cut]).contains("empty or truncated"));
    let joints = base.find("\ng joint-").unwrap();
    assert!(load("no_joints.obj", &base[..joints]).contains("no 'joint-*' groups"));
    assert!(load("no_body.obj", &base.replace("\ng body\n", "\ng skin\n")).contains("no 'body' group"));
}

#[test]
fn rig_naming_a_missing_group_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let obj = ObjMesh::parse("g joint-a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", Path::new("m.obj")).unwrap();
    let rig = write(
        dir.path(),
        "rig.json",
        r#"{"A": {"head": {"strategy": "CUBE", "cube_name": "joint-a"}, "parent": ""},
        "B": {"head": {"strategy": "CUBE", "cube_name": "joint-missing"}, "parent": "A"}}"#,
    );
    let e = Rig::load(&rig, &obj, 100.0).unwrap_err().to_string();
    assert!(e.contains("rig.json") && e.contains("bone 'B'") && e.contains("no group 'joint-missing'"), "{e}");
    let rig =
        write(dir.path(), "rig2.json", r#"{"A": {"head": {"strategy": "VERTEX", "vertex_index": 9}, "parent": ""}}"#);
    let e = Rig::load(&rig, &obj, 100.0).unwrap_err().to_string();
    assert!(e.contains("vertex index 9 out of range"), "{e}");
    let rig = write(
        dir.path(),
        "rig3.json",
        r#"{"A": {"head": {"strategy": "CUBE", "cube_name": "joint-a"}, "parent": "Z"}}"#,
    );
    let e = Rig::load(&rig, &obj, 100.0).unwrap_err().to_string();
    assert!(e.contains("parent 'Z'"), "{e}");
    let rig = write(dir.path(), "rig4.json", "{\"A\": {\n\"head\": [1,");
    let e = Rig::load(&rig, &obj, 100.0).unwrap_err().to_string();
    assert!(e.contains("rig4.json:") && e.contains("invalid JSON"), "{e}");
}

#[test]
fn weights_naming_a_missing_bone_or_leaving_a_vertex_unweighted_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let obj = ObjMesh::parse("g joint-a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", Path::new("m.obj")).unwrap();
    let rig =
        write(dir.path(), "rig.json", r#"{"A": {"head": {"strategy": "CUBE", "cube_name": "joint-a"}, "parent": ""}}"#);
    let rig = Rig::load(&rig, &obj, 100.0).unwrap();
    let w = write(dir.path(), "w.json", r#"{"weights": {"A": [[0, 1.0], [1, 1.0]], "Ghost": [[2, 1.0]]}}"#);
    let e = SkinWeights::load(&w, &rig, 3).unwrap_err().to_string();
    assert!(e.contains("w.json") && e.contains("'Ghost'"), "{e}");
    let w = write(dir.path(), "w2.json", r#"{"weights": {"A": [[0, 1.0], [1, 1.0]]}}"#);
    let e = SkinWeights::load(&w, &rig, 3).unwrap_err().to_string();
    assert!(e.contains("vertex 2 has no skinning weight"), "{e}");
    let w = write(dir.path(), "w3.json", r#"{"weights": {"A": [[0, 1.0], [1, 1.0], [7, 1.0]]}}"#);
    let e = SkinWeights::load(&w, &rig, 3).unwrap_err().to_string();
    assert!(e.contains("vertex 7 out of range"), "{e}");
    // Unnormalised weights are renormalised.
    let w = write(dir.path(), "w4.json", r#"{"weights": {"A": [[0, 2.0], [1, 0.5], [2, 3.0]]}}"#);
    let sw = SkinWeights::load(&w, &rig, 3).unwrap();
    assert!(sw.weights.iter().all(|w| (*w - 1.0).abs() < 1e-6));
}

#[test]
fn obj_with_an_out_of_range_index_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "broken.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf 1 2 4\n");
    let e = ObjMesh::read(&p).unwrap_err().to_string();
    assert!(e.contains("broken.obj:6") && e.contains("vertex index 4 out of range"), "{e}");
}
