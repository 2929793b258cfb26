//! MakeHuman rigs (`rig.*.json`) and skinning weights (`weights.*.json`), any rig in that format.
//! Joint positions come from the mesh itself (CUBE / VERTEX / MEAN strategies), converted to mm.

use crate::error::{GeometryError, Result};
use crate::io::read_text;
use crate::obj::ObjMesh;
use glam::Vec3;
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

/// Skinning influences kept per vertex.
pub const MAX_INFLUENCES: usize = 8;

/// A joint hierarchy in rest pose; joints are ordered so that a parent precedes its children.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    pub names: Vec<String>,
    pub parents: Vec<Option<usize>>,
    /// Rest-pose joint positions, millimetres.
    pub rest: Vec<Vec3>,
}

impl Rig {
    /// Reads a MakeHuman rig; `mesh` supplies the joint positions, `mm_per_unit` converts them.
    pub fn load(path: &Path, mesh: &ObjMesh, mm_per_unit: f32) -> Result<Rig> {
        let json: Value = serde_json::from_str(&read_text(path)?)
            .map_err(|e| GeometryError::parse(path, e.line(), format!("invalid JSON: {e}")))?;
        let bones = json.as_object().ok_or_else(|| GeometryError::invalid(path, "a rig is a JSON object of bones"))?;
        let bad = |bone: &str, msg: String| GeometryError::invalid(path, format!("bone '{bone}': {msg}"));
        let mut parent_name: HashMap<&str, Option<&str>> = HashMap::new();
        let mut position: HashMap<&str, Vec3> = HashMap::new();
        let vertex = |bone: &str, i: &Value| -> Result<Vec3> {
            let i = i.as_u64().ok_or_else(|| bad(bone, "vertex index is not a number".into()))? as usize;
            mesh.positions.get(i).copied().ok_or_else(|| {
                bad(bone, format!("vertex index {i} out of range (mesh has {} vertices)", mesh.positions.len()))
            })
        };
        for (name, bone) in bones {
            let head = bone.get("head").ok_or_else(|| bad(name, "no 'head'".into()))?;
            let strategy = head.get("strategy").and_then(Value::as_str).unwrap_or("");
            let p = match strategy {
                "CUBE" => {
                    let cube = head
                        .get("cube_name")
                        .and_then(Value::as_str)
                        .ok_or_else(|| bad(name, "CUBE without 'cube_name'".into()))?;
                    let verts =
                        mesh.group_vertices(cube).ok_or_else(|| bad(name, format!("mesh has no group '{cube}'")))?;
                    mean(verts.iter().map(|&i| mesh.positions[i as usize]))
                }
                "VERTEX" => vertex(name, head.get("vertex_index").unwrap_or(&Value::Null))?,
                "MEAN" => {
                    let idx = head.get("vertex_indices").and_then(Value::as_array).filter(|a| !a.is_empty());
                    let idx = idx.ok_or_else(|| bad(name, "MEAN without 'vertex_indices'".into()))?;
                    mean(idx.iter().map(|i| vertex(name, i)).collect::<Result<Vec<_>>>()?.into_iter())
                }
                other => return Err(bad(name, format!("unknown head strategy '{other}'"))),
            };
            let parent = bone.get("parent").and_then(Value::as_str).filter(|p| !p.is_empty());
            parent_name.insert(name, parent);
            position.insert(name, p * mm_per_unit);
        }
        // Order parents first: depth-first from the roots, children by name.
        let mut children: HashMap<Option<&str>, Vec<&str>> = HashMap::new();
        for (&n, &p) in &parent_name {
            if let Some(p) = p
                && !parent_name.contains_key(p)
            {
                return Err(bad(n, format!("parent '{p}' is not a bone of the rig")));
            }
            children.entry(p).or_default().push(n);
        }
        children.values_mut().for_each(|v| v.sort_unstable());
        let mut rig = Rig { names: Vec::new(), parents: Vec::new(), rest: Vec::new() };
        let mut stack: Vec<(&str, Option<usize>)> =
            children.get(&None).map(|r| r.iter().rev().map(|&n| (n, None)).collect()).unwrap_or_default();
        if stack.is_empty() {
            return Err(GeometryError::invalid(path, "the rig has no root bone"));
        }
        while let Some((n, parent)) = stack.pop() {
            let idx = rig.names.len();
            rig.names.push(n.to_string());
            rig.parents.push(parent);
            rig.rest.push(position[n]);
            if let Some(c) = children.get(&Some(n)) {
                stack.extend(c.iter().rev().map(|&c| (c, Some(idx))));
            }
        }
        if rig.names.len() != parent_name.len() {
            return Err(GeometryError::invalid(path, "the rig's parent links form a cycle"));
        }
        Ok(rig)
    }

    pub fn len(&self) -> usize {
        self.names.len()
    }

    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    pub fn children(&self, j: usize) -> impl Iterator<Item = usize> + '_ {
        self.parents.iter().enumerate().filter(move |(_, p)| **p == Some(j)).map(|(c, _)| c)
    }
}

fn mean(it: impl Iterator<Item = Vec3>) -> Vec3 {
    let (s, n) = it.fold((Vec3::ZERO, 0usize), |(s, n), p| (s + p, n + 1));
    s / n.max(1) as f32
}

/// Sparse per-vertex skinning weights (≤ [`MAX_INFLUENCES`], each vertex's weights sum to 1).
#[derive(Clone, Debug, PartialEq)]
pub struct SkinWeights {
    /// Influences of vertex v are `offsets[v]..offsets[v + 1]`.
    pub offsets: Vec<usize>,
    pub joints: Vec<u16>,
    pub weights: Vec<f32>,
}

impl SkinWeights {
    /// Reads `{"weights": {bone: [[vertex, w], ...]}}` for a mesh of `num_vertices` vertices.
    /// Keeps the largest [`MAX_INFLUENCES`] per vertex and renormalises; a vertex without any
    /// weight, a bone not in the rig, or an index out of range is an error.
    pub fn load(path: &Path, rig: &Rig, num_vertices: usize) -> Result<SkinWeights> {
        let json: Value = serde_json::from_str(&read_text(path)?)
            .map_err(|e| GeometryError::parse(path, e.line(), format!("invalid JSON: {e}")))?;
        let table = json
            .get("weights")
            .and_then(Value::as_object)
            .ok_or_else(|| GeometryError::invalid(path, "no 'weights' object"))?;
        let mut per_vertex: Vec<Vec<(u16, f32)>> = vec![Vec::new(); num_vertices];
        for (bone, list) in table {
            let j = rig.index(bone).ok_or_else(|| {
                GeometryError::invalid(path, format!("weights name bone '{bone}', which the rig does not have"))
            })?;
            let list =
                list.as_array().ok_or_else(|| GeometryError::invalid(path, format!("bone '{bone}': not a list")))?;
            for e in list {
                let pair = e.as_array().filter(|a| a.len() == 2);
                let (v, w) =
                    pair.and_then(|a| Some((a[0].as_u64()? as usize, a[1].as_f64()? as f32))).ok_or_else(|| {
                        GeometryError::invalid(path, format!("bone '{bone}': entry {e} is not [vertex, weight]"))
                    })?;
                if v >= num_vertices {
                    return Err(GeometryError::invalid(
                        path,
                        format!("bone '{bone}': vertex {v} out of range (mesh has {num_vertices})"),
                    ));
                }
                if !w.is_finite() || w < 0.0 {
                    return Err(GeometryError::invalid(path, format!("bone '{bone}': vertex {v} has weight {w}")));
                }
                if w > 0.0 {
                    per_vertex[v].push((j as u16, w));
                }
            }
        }
        let mut out = SkinWeights { offsets: vec![0], joints: Vec::new(), weights: Vec::new() };
        for (v, mut inf) in per_vertex.into_iter().enumerate() {
            inf.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            inf.truncate(MAX_INFLUENCES);
            let total: f32 = inf.iter().map(|x| x.1).sum();
            if inf.is_empty() || total <= 0.0 {
                return Err(GeometryError::invalid(path, format!("vertex {v} has no skinning weight")));
            }
            for (j, w) in inf {
                out.joints.push(j);
                out.weights.push(w / total);
            }
            out.offsets.push(out.joints.len());
        }
        Ok(out)
    }

    pub fn num_vertices(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Influences of one vertex as (joint, weight).
    pub fn of(&self, v: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let r = self.offsets[v]..self.offsets[v + 1];
        self.joints[r.clone()].iter().zip(&self.weights[r]).map(|(&j, &w)| (j as usize, w))
    }

    /// Weights of the listed parent vertices, in that order (e.g. a sub-mesh's vertex map).
    pub fn subset(&self, vertices: &[u32]) -> SkinWeights {
        let mut out = SkinWeights { offsets: vec![0], joints: Vec::new(), weights: Vec::new() };
        for &v in vertices {
            for (j, w) in self.of(v as usize) {
                out.joints.push(j as u16);
                out.weights.push(w);
            }
            out.offsets.push(out.joints.len());
        }
        out
    }

    /// Dense `[num_vertices × num_joints]` matrix, row-major (for the networks' constant tensors).
    pub fn dense(&self, num_joints: usize) -> Vec<f32> {
        let mut d = vec![0.0; self.num_vertices() * num_joints];
        for v in 0..self.num_vertices() {
            for (j, w) in self.of(v) {
                d[v * num_joints + j] = w;
            }
        }
        d
    }
}
