//! Wavefront OBJ reader and writer of the project's own. Unlike `tobj` it keeps **global** vertex
//! indices across `g` groups (the MakeHuman weights, targets and joint cubes index them), keeps UV
//! indices separate from position indices (seams), and fans polygons into triangles.

use crate::error::{GeometryError, Result};
use crate::io::{read_text, write_atomic};
use glam::{Vec2, Vec3};
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;

/// Marks a face corner without a texture coordinate.
pub const NO_UV: u32 = u32::MAX;

/// A named `g` group: the triangles listed under it (a name may appear several times).
#[derive(Clone, Debug, PartialEq)]
pub struct ObjGroup {
    pub name: String,
    pub faces: Vec<usize>,
}

/// An OBJ file as read, in the file's own units.
#[derive(Clone, Debug, Default)]
pub struct ObjMesh {
    pub positions: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    /// Triangles as position indices (0-based, global over the file).
    pub faces: Vec<[u32; 3]>,
    /// Per triangle the `vt` indices, or [`NO_UV`].
    pub face_uvs: Vec<[u32; 3]>,
    pub groups: Vec<ObjGroup>,
}

impl ObjMesh {
    pub fn read(path: &Path) -> Result<Self> {
        Self::parse(&read_text(path)?, path)
    }

    /// Parses OBJ text; `path` only names the source in errors.
    ///
    /// One pass over the lines (~125 lines): each record kind is parsed where it is matched,
    /// and every malformed one is named with its line.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let mut m = ObjMesh::default();
        let mut current: Option<usize> = None;
        let mut polygons: Vec<(usize, Vec<(i64, Option<i64>)>)> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line_no = i + 1;
            let line = raw.split('#').next().unwrap_or("").trim();
            let mut it = line.split_whitespace();
            let Some(tag) = it.next() else { continue };
            let floats = |it: std::str::SplitWhitespace, n: usize| -> Result<Vec<f32>> {
                let vals: Vec<f32> = it
                    .take(n)
                    .map(|s| {
                        s.parse::<f32>().map_err(|_| GeometryError::parse(path, line_no, format!("bad number '{s}'")))
                    })
                    .collect::<Result<_>>()?;
                if vals.len() < n {
                    return Err(GeometryError::parse(path, line_no, format!("'{tag}' needs {n} numbers")));
                }
                if vals.iter().any(|v| !v.is_finite()) {
                    return Err(GeometryError::parse(path, line_no, "non-finite coordinate"));
                }
                Ok(vals)
            };
            match tag {
                "v" => {
                    let v = floats(it, 3)?;
                    m.positions.push(Vec3::new(v[0], v[1], v[2]));
                }
                "vt" => {
                    let v = floats(it, 2)?;
                    m.uvs.push(Vec2::new(v[0], v[1]));
                }
                "g" => {
                    let name = it.collect::<Vec<_>>().join(" ");
                    let idx = match m.groups.iter().position(|g| g.name == name) {
                        Some(idx) => idx,
                        None => {
                            m.groups.push(ObjGroup { name, faces: Vec::new() });
                            m.groups.len() - 1
                        }
                    };
                    current = Some(idx);
                }
                "f" => {
                    let mut corners = Vec::new();
                    for tok in it {
                        let mut parts = tok.split('/');
                        let parse_idx = |s: Option<&str>| -> Result<Option<i64>> {
                            match s {
                                None | Some("") => Ok(None),
                                Some(s) => s.parse::<i64>().map(Some).map_err(|_| {
                                    GeometryError::parse(path, line_no, format!("bad face index '{tok}'"))
                                }),
                            }
                        };
                        let v = parse_idx(parts.next())?.ok_or_else(|| {
                            GeometryError::parse(path, line_no, format!("face corner '{tok}' has no vertex"))
                        })?;
                        let vt = parse_idx(parts.next())?;
                        corners.push((v, vt));
                    }
                    if corners.len() < 3 {
                        return Err(GeometryError::parse(path, line_no, "a face needs at least 3 corners"));
                    }
                    // Resolve relative (negative) indices against the counts seen so far.
                    let (nv, nt) = (m.positions.len() as i64, m.uvs.len() as i64);
                    let mut resolved = Vec::with_capacity(corners.len());
                    for (v, vt) in corners {
                        let rv = if v < 0 { nv + v } else { v - 1 };
                        let rt = vt.map(|t| if t < 0 { nt + t } else { t - 1 });
                        resolved.push((rv, rt));
                    }
                    polygons.push((line_no, resolved));
                    let g = current.unwrap_or_else(|| {
                        if m.groups.first().is_none_or(|g| g.name != "default") {
                            m.groups.insert(0, ObjGroup { name: "default".into(), faces: Vec::new() });
                        }
                        0
                    });
                    current = Some(g);
                    // Group membership is recorded after triangulation below.
                    m.groups[g].faces.push(polygons.len() - 1);
                }
                _ => {} // vn, s, usemtl, mtllib, l, p: not needed
            }
        }
        // Validate indices and fan-triangulate.
        let (nv, nt) = (m.positions.len() as i64, m.uvs.len() as i64);
        let mut first_tri = Vec::with_capacity(polygons.len() + 1);
        for (line_no, poly) in &polygons {
            first_tri.push(m.faces.len());
            for &(v, vt) in poly {
                if v < 0 || v >= nv {
                    return Err(GeometryError::parse(
                        path,
                        *line_no,
                        format!("vertex index {} out of range (file has {nv} vertices)", v + 1),
                    ));
                }
                if let Some(t) = vt
                    && (t < 0 || t >= nt)
                {
                    return Err(GeometryError::parse(
                        path,
                        *line_no,
                        format!("texture index {} out of range (file has {nt} texture coordinates)", t + 1),
                    ));
                }
            }
            let has_uv = poly.iter().all(|c| c.1.is_some());
            for k in 1..poly.len() - 1 {
                let c = [poly[0], poly[k], poly[k + 1]];
                m.faces.push(c.map(|c| c.0 as u32));
                m.face_uvs.push(if has_uv { c.map(|c| c.1.unwrap() as u32) } else { [NO_UV; 3] });
            }
        }
        first_tri.push(m.faces.len());
        for g in &mut m.groups {
            g.faces = g.faces.iter().flat_map(|&p| first_tri[p]..first_tri[p + 1]).collect();
        }
        m.groups.retain(|g| !g.faces.is_empty());
        Ok(m)
    }

    pub fn group(&self, name: &str) -> Option<&ObjGroup> {
        self.groups.iter().find(|g| g.name == name)
    }

    /// Sorted unique vertex indices used by a group's faces.
    pub fn group_vertices(&self, name: &str) -> Option<Vec<u32>> {
        let g = self.group(name)?;
        let set: BTreeSet<u32> = g.faces.iter().flat_map(|&f| self.faces[f]).collect();
        Some(set.into_iter().collect())
    }

    /// True when every triangle has texture coordinates.
    pub fn has_uvs(&self) -> bool {
        !self.faces.is_empty() && self.face_uvs.iter().all(|t| t[0] != NO_UV)
    }
}

/// Writes a triangle mesh as OBJ (positions as given, e.g. millimetres), with UVs when given.
pub fn write_obj(
    path: &Path,
    positions: &[Vec3],
    faces: &[[u32; 3]],
    uv: Option<(&[Vec2], &[[u32; 3]])>,
) -> Result<()> {
    write_atomic(path, obj_text(positions, faces, uv, None).as_bytes())
}

/// A textured OBJ: `mtllib MTL`, `usemtl MATERIAL` and its UVs (see [`write_mtl`]).
pub fn write_textured_obj(
    path: &Path,
    positions: &[Vec3],
    faces: &[[u32; 3]],
    uv: (&[Vec2], &[[u32; 3]]),
    mtl: &str,
    material: &str,
) -> Result<()> {
    write_atomic(path, obj_text(positions, faces, Some(uv), Some((mtl, material))).as_bytes())
}

/// An MTL file of one unlit material whose diffuse colour is the image `texture` (a path
/// relative to the MTL file).
pub fn write_mtl(path: &Path, material: &str, texture: &str) -> Result<()> {
    let text =
        format!("# twolayer material\nnewmtl {material}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd {texture}\n");
    write_atomic(path, text.as_bytes())
}

fn obj_text(
    positions: &[Vec3],
    faces: &[[u32; 3]],
    uv: Option<(&[Vec2], &[[u32; 3]])>,
    material: Option<(&str, &str)>,
) -> String {
    let mut s = String::with_capacity(positions.len() * 40 + faces.len() * 30);
    s.push_str("# twolayer mesh, units: millimetres\n");
    if let Some((mtl, name)) = material {
        let _ = writeln!(s, "mtllib {mtl}\nusemtl {name}");
    }
    for p in positions {
        let _ = writeln!(s, "v {:.4} {:.4} {:.4}", p.x, p.y, p.z);
    }
    match uv {
        Some((uvs, face_uvs)) => {
            for t in uvs {
                let _ = writeln!(s, "vt {:.6} {:.6}", t.x, t.y);
            }
            for (f, t) in faces.iter().zip(face_uvs) {
                let _ = writeln!(s, "f {}/{} {}/{} {}/{}", f[0] + 1, t[0] + 1, f[1] + 1, t[1] + 1, f[2] + 1, t[2] + 1);
            }
        }
        None => {
            for f in faces {
                let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quads_are_fanned_and_groups_keep_global_indices() {
        let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
                    g a\nf 1/1 2/2 3/3 4/4\ng b\nf 2 5 3\ng a\nf -5 -4 -1\n";
        let m = ObjMesh::parse(text, Path::new("t.obj")).unwrap();
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [1, 4, 2], [0, 1, 4]]);
        assert_eq!(m.face_uvs[1], [0, 2, 3]);
        assert_eq!(m.face_uvs[2], [NO_UV; 3]);
        assert_eq!(m.group("a").unwrap().faces, vec![0, 1, 3]);
        assert_eq!(m.group_vertices("b").unwrap(), vec![1, 2, 4]);
    }

    #[test]
    fn out_of_range_index_names_the_line() {
        let e = ObjMesh::parse("v 0 0 0\nv 1 0 0\nf 1 2 7\n", Path::new("bad.obj")).unwrap_err().to_string();
        assert!(e.contains("bad.obj:3") && e.contains("out of range"), "{e}");
        let e = ObjMesh::parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/4 2/1 3/1\nvt 0 0\n", Path::new("t.obj"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("texture index 4 out of range"), "{e}");
        let e = ObjMesh::parse("v 0 zero 0\n", Path::new("t.obj")).unwrap_err().to_string();
        assert!(e.contains("t.obj:1") && e.contains("bad number"), "{e}");
    }
}

#[cfg(test)]
mod write_tests {
    use super::*;

    #[test]
    fn written_obj_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.obj");
        let pos = [Vec3::new(1.5, -2.0, 3.25), Vec3::X, Vec3::Y];
        let uvs = [Vec2::new(0.25, 0.5), Vec2::ONE, Vec2::ZERO];
        write_obj(&p, &pos, &[[0, 1, 2]], Some((&uvs, &[[2, 1, 0]]))).unwrap();
        let m = ObjMesh::read(&p).unwrap();
        assert_eq!(m.positions, pos);
        assert_eq!(m.uvs, uvs);
        assert_eq!((m.faces[0], m.face_uvs[0]), ([0, 1, 2], [2, 1, 0]));
    }
}
