//! glTF 2.0 binary (`.glb`) of an animated layered mesh: one node and mesh per layer (so a viewer
//! can hide a layer), each with its texture as an embedded PNG and an unlit material
//! (`KHR_materials_unlit`: the textures already hold the capture's shading), and the animation as
//! **morph targets, one per frame after the first, with one-hot weights keyed per frame** (LINEAR
//! interpolation blends neighbouring frames). The `n · (n − 1)` weights of `n` frames are a
//! sparse accessor (zeros, and the `n − 1` ones with their indices), so the file grows linearly
//! with the clip: per frame one target of the split vertices' offsets (12 bytes each), 8 bytes of
//! weights and 4 of time. A clip whose file would pass the 4 GiB a GLB's 32-bit lengths can hold
//! is refused, naming its size and the most frames that fit. Morph targets rather than the skeleton with skinning:
//! the decoded geometry of each frame is the network's, not a function of the pose alone, so a
//! skinned rig would need a corrective target per frame anyway; targets alone reproduce every
//! decoded vertex exactly and play in every glTF viewer.
//!
//! Units: the project's millimetres become glTF's metres here (× 0.001); both are +Y up and
//! right-handed. UVs flip to glTF's top-left origin (`v' = 1 − v`). A vertex on a UV seam is split
//! into one glTF vertex per (vertex, UV) pair, as glTF attributes are per vertex.

use crate::error::{GeometryError, Result};
use crate::io::write_atomic;
use crate::uv::UvLayout;
use glam::Vec3;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::path::Path;

const GLB_MAGIC: u32 = 0x4654_6C67;
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// One layer of the file.
pub struct GltfLayer<'a> {
    /// Node and mesh name (`body`, `clothing`).
    pub name: &'a str,
    pub faces: &'a [[u32; 3]],
    pub uv: &'a UvLayout,
    /// Vertex positions of every frame (mm); at least one frame.
    pub frames: &'a [Vec<Vec3>],
    /// The layer's texture, PNG-encoded.
    pub texture_png: &'a [u8],
    /// Draw both sides of the faces (an open garment seen from inside).
    pub double_sided: bool,
}

/// The binary chunk and the JSON that points into it, built together.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    /// A float accessor of `kind` ("SCALAR", "VEC2", "VEC3") over `data`, with min / max when asked.
    fn floats(&mut self, data: &[f32], kind: &str, width: usize, target: Option<u32>, bounds: bool) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, target);
        let mut a = json!({"bufferView": view, "componentType": FLOAT, "count": data.len() / width, "type": kind});
        if bounds {
            let (mut lo, mut hi) = (vec![f32::INFINITY; width], vec![f32::NEG_INFINITY; width]);
            for c in data.chunks(width) {
                for k in 0..width {
                    lo[k] = lo[k].min(c[k]);
                    hi[k] = hi[k].max(c[k]);
                }
            }
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// A SCALAR float accessor of `count` zeros but `values` at the (increasing) `at`.
    fn sparse(&mut self, count: usize, at: &[u32], values: &[f32]) -> usize {
        let at_bytes: Vec<u8> = at.iter().flat_map(|x| x.to_le_bytes()).collect();
        let value_bytes: Vec<u8> = values.iter().flat_map(|x| x.to_le_bytes()).collect();
        let (at_view, value_view) = (self.view(&at_bytes, None), self.view(&value_bytes, None));
        self.accessors.push(json!({
            "componentType": FLOAT, "count": count, "type": "SCALAR",
            "sparse": {
                "count": at.len(),
                "indices": {"bufferView": at_view, "componentType": UNSIGNED_INT},
                "values": {"bufferView": value_view},
            },
        }));
        self.accessors.len() - 1
    }

    fn indices(&mut self, data: &[u32], max: u32) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(ELEMENT_ARRAY_BUFFER));
        self.accessors.push(json!({
            "bufferView": view, "componentType": UNSIGNED_INT, "count": data.len(), "type": "SCALAR",
            "min": [0], "max": [max],
        }));
        self.accessors.len() - 1
    }
}

/// The GLB of `layers` animated at `fps` (all layers must have the same number of frames).
///
/// Writes the GLB's buffers, accessors, nodes and animation in the file's order (~145 lines of
/// one layout, kept together so that every index it writes is defined beside its use).
pub fn glb_bytes(layers: &[GltfLayer], fps: f32) -> Result<Vec<u8>> {
    let invalid = |msg: String| GeometryError::Other(format!("glTF export: {msg}"));
    let n = layers.first().map_or(0, |l| l.frames.len());
    if n == 0 || layers.iter().any(|l| l.frames.len() != n) {
        return Err(invalid("every layer needs the same number of frames, at least one".into()));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(invalid(format!("fps must be positive, got {fps}")));
    }
    let mut b = Builder::default();
    check_size(layers, n)?;
    let (mut meshes, mut nodes, mut materials, mut textures, mut images) = (vec![], vec![], vec![], vec![], vec![]);
    let mut channels = vec![];
    let mut samplers = vec![];
    let times: Vec<f32> = (0..n).map(|i| i as f32 / fps).collect();
    let time_accessor = (n > 1).then(|| b.floats(&times, "SCALAR", 1, None, true));
    for (li, layer) in layers.iter().enumerate() {
        if layer.uv.face_uvs.len() != layer.faces.len() {
            return Err(invalid(format!(
                "{}: {} faces but {} UV faces",
                layer.name,
                layer.faces.len(),
                layer.uv.face_uvs.len()
            )));
        }
        // One glTF vertex per (vertex, UV) pair.
        let mut index: HashMap<(u32, u32), u32> = HashMap::new();
        let mut corners: Vec<(u32, u32)> = Vec::new();
        let mut tris = Vec::with_capacity(layer.faces.len() * 3);
        for (f, t) in layer.faces.iter().zip(&layer.uv.face_uvs) {
            for k in 0..3 {
                let key = (f[k], t[k]);
                let next = corners.len() as u32;
                let i = *index.entry(key).or_insert_with(|| {
                    corners.push(key);
                    next
                });
                tris.push(i);
            }
        }
        for frame in layer.frames {
            if let Some(&(v, _)) = corners.iter().find(|&&(v, _)| v as usize >= frame.len()) {
                return Err(invalid(format!(
                    "{}: face vertex {v} but {} vertices in a frame",
                    layer.name,
                    frame.len()
                )));
            }
            if frame.iter().any(|p| !p.is_finite()) {
                return Err(invalid(format!("{}: non-finite vertex position", layer.name)));
            }
        }
        if let Some(&(_, t)) = corners.iter().find(|&&(_, t)| t as usize >= layer.uv.uvs.len()) {
            return Err(invalid(format!("{}: UV index {t} but {} UVs", layer.name, layer.uv.uvs.len())));
        }
        let metres = |frame: &[Vec3]| -> Vec<f32> {
            corners.iter().flat_map(|&(v, _)| (frame[v as usize] * 1e-3).to_array()).collect()
        };
        let base = metres(&layer.frames[0]);
        let position = b.floats(&base, "VEC3", 3, Some(ARRAY_BUFFER), true);
        let uvs: Vec<f32> = corners
            .iter()
            .flat_map(|&(_, t)| {
                let uv = layer.uv.uvs[t as usize];
                [uv.x, 1.0 - uv.y]
            })
            .collect();
        let texcoord = b.floats(&uvs, "VEC2", 2, Some(ARRAY_BUFFER), false);
        let indices = b.indices(&tris, corners.len().saturating_sub(1) as u32);
        // Frame i (i ≥ 1) is morph target i − 1: its offset from the first frame.
        let targets: Vec<Value> = layer.frames[1..]
            .iter()
            .map(|frame| {
                let d: Vec<f32> = metres(frame).iter().zip(&base).map(|(p, q)| p - q).collect();
                json!({"POSITION": b.floats(&d, "VEC3", 3, Some(ARRAY_BUFFER), true)})
            })
            .collect();
        let image_view = b.view(layer.texture_png, None);
        images.push(json!({"bufferView": image_view, "mimeType": "image/png", "name": layer.name}));
        textures.push(json!({"source": li, "sampler": 0}));
        materials.push(json!({
            "name": layer.name,
            "pbrMetallicRoughness": {"baseColorTexture": {"index": li}, "metallicFactor": 0.0, "roughnessFactor": 1.0},
            "doubleSided": layer.double_sided,
            "extensions": {"KHR_materials_unlit": {}},
        }));
        let mut primitive = json!({
            "attributes": {"POSITION": position, "TEXCOORD_0": texcoord},
            "indices": indices, "material": li, "mode": 4,
        });
        let mut mesh = json!({"name": layer.name});
        if !targets.is_empty() {
            primitive["targets"] = json!(targets);
            mesh["weights"] = json!(vec![0.0f32; n - 1]);
        }
        mesh["primitives"] = json!([primitive]);
        meshes.push(mesh);
        nodes.push(json!({"name": layer.name, "mesh": li}));
        if let Some(input) = time_accessor {
            // Key i: all weights 0 but target i − 1's (frame 0: all 0), stored sparse.
            let at: Vec<u32> = (1..n).map(|i| (i * (n - 1) + i - 1) as u32).collect();
            let output = b.sparse(n * (n - 1), &at, &vec![1.0; n - 1]);
            samplers.push(json!({"input": input, "output": output, "interpolation": "LINEAR"}));
            channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": li, "path": "weights"}}));
        }
    }
    nodes.push(json!({"name": "avatar", "children": (0..layers.len()).collect::<Vec<_>>()}));
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": "twolayer"},
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0,
        "scenes": [{"name": "avatar", "nodes": [layers.len()]}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "textures": textures,
        "images": images,
        "samplers": [{"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.bin.len()}],
    });
    if !channels.is_empty() {
        doc["animations"] = json!([{"name": "clip", "channels": channels, "samplers": samplers}]);
    }
    let mut json_bytes = serde_json::to_vec(&doc).map_err(|e| invalid(e.to_string()))?;
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    let mut bin = b.bin;
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    for w in [GLB_MAGIC, 2, total as u32, json_bytes.len() as u32, CHUNK_JSON] {
        out.extend_from_slice(&w.to_le_bytes());
    }
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin);
    Ok(out)
}

/// Refuses a clip of `frames` frames whose GLB would pass the 4 GiB its 32-bit lengths hold,
/// naming its size and the most frames that fit (`layers`' own frames are not read: a caller can
/// check before decoding the clip).
pub fn check_size(layers: &[GltfLayer], frames: usize) -> Result<()> {
    // Per frame: one target of the split vertices' offsets, a sparse weight (index + value), a time.
    let per_frame: usize = layers.iter().map(|l| 12 * split_vertices(l) + 8).sum::<usize>() + 4;
    let fixed: usize = layers.iter().map(|l| 20 * split_vertices(l) + 12 * l.faces.len() + l.texture_png.len()).sum();
    let limit = u32::MAX as usize - (1 << 20) * (1 + layers.len()); // room for the JSON
    if fixed + per_frame * frames > limit {
        return Err(GeometryError::Other(format!(
            "glTF export: {frames} frames make a {:.2} GB file, over the 4 GiB a GLB can hold: export at most {} frames per file (--frames)",
            (fixed + per_frame * frames) as f64 / 1e9,
            limit.saturating_sub(fixed) / per_frame
        )));
    }
    Ok(())
}

/// The glTF vertices of a layer: its distinct (vertex, UV) corners.
fn split_vertices(layer: &GltfLayer) -> usize {
    let corners: std::collections::HashSet<(u32, u32)> =
        layer.faces.iter().zip(&layer.uv.face_uvs).flat_map(|(f, t)| (0..3).map(move |k| (f[k], t[k]))).collect();
    corners.len()
}

/// Writes [`glb_bytes`] atomically.
pub fn write_glb(path: &Path, layers: &[GltfLayer], fps: f32) -> Result<()> {
    write_atomic(path, &glb_bytes(layers, fps)?)
}

/// A GLB file split into its JSON document and binary chunk.
pub struct Glb {
    pub json: Value,
    pub bin: Vec<u8>,
}

impl Glb {
    /// Parses a GLB's container (header, JSON chunk, optional BIN chunk); `path` names errors.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Glb> {
        let bad =
            |msg: &str| GeometryError::Invalid { path: path.to_path_buf(), msg: format!("not a glTF binary: {msg}") };
        let word =
            |at: usize| -> Option<u32> { bytes.get(at..at + 4).map(|b| u32::from_le_bytes(b.try_into().unwrap())) };
        if word(0) != Some(GLB_MAGIC) {
            return Err(bad("no `glTF` magic"));
        }
        if word(4) != Some(2) {
            return Err(bad("version is not 2"));
        }
        if word(8).map(|l| l as usize) != Some(bytes.len()) {
            return Err(bad("the header's length is not the file's"));
        }
        let json_len = word(12).ok_or_else(|| bad("truncated"))? as usize;
        if word(16) != Some(CHUNK_JSON) {
            return Err(bad("the first chunk is not JSON"));
        }
        let json_bytes = bytes.get(20..20 + json_len).ok_or_else(|| bad("the JSON chunk is truncated"))?;
        let json: Value = serde_json::from_slice(json_bytes).map_err(|e| bad(&format!("JSON chunk: {e}")))?;
        let at = 20 + json_len;
        let bin = match word(at) {
            None => Vec::new(),
            Some(len) => {
                if word(at + 4) != Some(CHUNK_BIN) {
                    return Err(bad("the second chunk is not BIN"));
                }
                bytes.get(at + 8..at + 8 + len as usize).ok_or_else(|| bad("the BIN chunk is truncated"))?.to_vec()
            }
        };
        Ok(Glb { json, bin })
    }

    pub fn read(path: &Path) -> Result<Glb> {
        let bytes = std::fs::read(path).map_err(|e| GeometryError::io(path, e))?;
        Glb::parse(&bytes, path)
    }

    /// The bytes of buffer view `view` from `offset`, `len` of them.
    fn bytes(&self, view: &Value, offset: &Value, len: usize) -> &[u8] {
        let v = &self.json["bufferViews"][view.as_u64().unwrap() as usize];
        let start = v["byteOffset"].as_u64().unwrap_or(0) as usize + offset.as_u64().unwrap_or(0) as usize;
        &self.bin[start..start + len]
    }

    /// The floats of accessor `i` of a file [`glb_bytes`] wrote (FLOAT, tightly packed, or sparse
    /// over zeros with UNSIGNED_INT indices); panics on others.
    pub fn floats(&self, i: usize) -> Vec<f32> {
        let a = &self.json["accessors"][i];
        let width = match a["type"].as_str().unwrap() {
            "SCALAR" => 1,
            "VEC2" => 2,
            "VEC3" => 3,
            t => panic!("accessor type {t}"),
        };
        let n = a["count"].as_u64().unwrap() as usize * width;
        let words = |b: &[u8]| b.chunks(4).map(|c| c.try_into().unwrap()).collect::<Vec<[u8; 4]>>();
        let mut out = match a.get("bufferView") {
            Some(view) => {
                words(self.bytes(view, &a["byteOffset"], 4 * n)).into_iter().map(f32::from_le_bytes).collect()
            }
            None => vec![0.0; n],
        };
        if let Some(sp) = a.get("sparse") {
            let k = sp["count"].as_u64().unwrap() as usize;
            let at = words(self.bytes(&sp["indices"]["bufferView"], &sp["indices"]["byteOffset"], 4 * k));
            let values = words(self.bytes(&sp["values"]["bufferView"], &sp["values"]["byteOffset"], 4 * k * width));
            for (j, idx) in at.into_iter().map(u32::from_le_bytes).enumerate() {
                for c in 0..width {
                    out[idx as usize * width + c] = f32::from_le_bytes(values[j * width + c]);
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;

    /// A unit square (two triangles) with a UV seam on its diagonal's far corner, in mm.
    fn square() -> (Vec<[u32; 3]>, UvLayout) {
        let faces = vec![[0, 1, 2], [0, 2, 3]];
        let uv = UvLayout {
            uvs: vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(0.0, 1.0),
                Vec2::new(0.5, 0.5),
            ],
            face_uvs: vec![[0, 1, 2], [0, 4, 3]],
        };
        (faces, uv)
    }

    #[test]
    fn frames_become_metres_targets_and_one_hot_keys() {
        let (faces, uv) = square();
        let f0 = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1000.0, 0.0, 0.0),
            Vec3::new(1000.0, 1000.0, 0.0),
            Vec3::new(0.0, 1000.0, 0.0),
        ];
        let f1: Vec<Vec3> = f0.iter().map(|p| *p + Vec3::new(0.0, 0.0, 250.0)).collect();
        let f2: Vec<Vec3> = f0.iter().map(|p| *p * 2.0).collect();
        let frames = vec![f0, f1, f2];
        let png = [0x89u8, b'P', b'N', b'G'];
        let layer =
            GltfLayer { name: "body", faces: &faces, uv: &uv, frames: &frames, texture_png: &png, double_sided: false };
        let bytes = glb_bytes(&[layer], 10.0).unwrap();
        assert_eq!(bytes.len() % 4, 0);
        let glb = Glb::parse(&bytes, Path::new("t.glb")).unwrap();
        let prim = &glb.json["meshes"][0]["primitives"][0];
        // Corner (2, uv 2) and (2, uv 4) differ: 5 glTF vertices for 4 mesh vertices.
        let pos = glb.floats(prim["attributes"]["POSITION"].as_u64().unwrap() as usize);
        assert_eq!(pos.len(), 5 * 3);
        assert_eq!(&pos[3..6], &[1.0, 0.0, 0.0]); // 1000 mm = 1 m
        assert_eq!(&pos[9..12], &[1.0, 1.0, 0.0]); // glTF vertex 3: vertex 2 again, for its second UV
        assert_eq!(&pos[12..15], &[0.0, 1.0, 0.0]);
        let uvs = glb.floats(prim["attributes"]["TEXCOORD_0"].as_u64().unwrap() as usize);
        assert_eq!(&uvs[0..2], &[0.0, 1.0]); // v flipped
        let targets = prim["targets"].as_array().unwrap();
        assert_eq!(targets.len(), 2);
        let t0 = glb.floats(targets[0]["POSITION"].as_u64().unwrap() as usize);
        assert!(t0.chunks(3).all(|d| d == [0.0, 0.0, 0.25]));
        let t1 = glb.floats(targets[1]["POSITION"].as_u64().unwrap() as usize);
        assert_eq!(&t1[3..6], &[1.0, 0.0, 0.0]); // 2000 mm − 1000 mm
        let sampler = &glb.json["animations"][0]["samplers"][0];
        let times = glb.floats(sampler["input"].as_u64().unwrap() as usize);
        assert_eq!(times, vec![0.0, 0.1, 0.2]);
        let output = sampler["output"].as_u64().unwrap() as usize;
        let w = glb.floats(output);
        assert_eq!(w, vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        // Only the ones are stored: the weights grow with the frames, not their square.
        assert!(glb.json["accessors"][output].get("bufferView").is_none());
        assert_eq!(glb.json["accessors"][output]["sparse"]["count"], 2);
        let img = &glb.json["images"][0];
        let view = &glb.json["bufferViews"][img["bufferView"].as_u64().unwrap() as usize];
        let at = view["byteOffset"].as_u64().unwrap() as usize;
        assert_eq!(&glb.bin[at..at + 4], &png);
        assert_eq!(glb.json["buffers"][0]["byteLength"].as_u64().unwrap() as usize, glb.bin.len());
    }

    #[test]
    fn mismatched_input_is_refused() {
        let (faces, uv) = square();
        let good = vec![vec![Vec3::ZERO; 4]];
        let short = vec![vec![Vec3::ZERO; 3]];
        let layer =
            |frames| GltfLayer { name: "body", faces: &faces, uv: &uv, frames, texture_png: &[], double_sided: false };
        let e = glb_bytes(&[layer(&short)], 30.0).err().unwrap().to_string();
        assert!(e.contains("face vertex 3"), "{e}");
        let two = vec![vec![Vec3::ZERO; 4], vec![Vec3::ZERO; 4]];
        let e = glb_bytes(&[layer(&good), layer(&two)], 30.0).err().unwrap().to_string();
        assert!(e.contains("same number of frames"), "{e}");
        // A clip whose file would pass 4 GiB, with its size and the most frames that fit.
        let big = UvLayout {
            uvs: vec![glam::Vec2::ZERO; 3],
            face_uvs: (0..300_000).map(|i| [i * 3, i * 3 + 1, i * 3 + 2]).collect(),
        };
        let big_faces: Vec<[u32; 3]> = (0..300_000).map(|i| [i * 3, i * 3 + 1, i * 3 + 2]).collect();
        let frames = vec![Vec::new(); 1300];
        let layer = GltfLayer {
            name: "body",
            faces: &big_faces,
            uv: &big,
            frames: &frames,
            texture_png: &[],
            double_sided: false,
        };
        let e = glb_bytes(&[layer], 30.0).err().unwrap().to_string();
        assert!(e.contains("1300 frames make a 14.06 GB file") && e.contains("at most 395 frames"), "{e}");
        let e = Glb::parse(b"GLTF....", Path::new("x.glb")).err().unwrap().to_string();
        assert!(e.contains("x.glb") && e.contains("magic"), "{e}");
    }
}
