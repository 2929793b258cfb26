//! PLY: a binary little-endian writer for meshes and point clouds with optional normals, and a
//! reader for what scanners write (ASCII or binary little-endian; float/double vertex
//! properties x y z [nx ny nz] plus any others, skipped; optional triangle/polygon faces).

use crate::error::{GeometryError, Result};
use crate::io::write_atomic;
use glam::Vec3;
use std::path::Path;

/// What a PLY file holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlyData {
    pub positions: Vec<Vec3>,
    pub normals: Option<Vec<Vec3>>,
    /// Polygons fanned into triangles.
    pub faces: Vec<[u32; 3]>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn read(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::U32 => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F32 => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            Scalar::F64 => f64::from_le_bytes(b[..8].try_into().unwrap()),
        }
    }
}

enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

/// Reads a PLY file; errors name the file and, in the header, the line.
///
/// One pass over the header and the body (~145 lines): every malformed case is named there,
/// with its header line.
pub fn read_ply(path: &Path) -> Result<PlyData> {
    let bytes = std::fs::read(path).map_err(|e| GeometryError::io(path, e))?;
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or_else(|| GeometryError::invalid(path, "not a PLY file (no end_header)"))?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| GeometryError::invalid(path, "PLY header is not text"))?;
    let mut body_start = end + 10;
    while body_start < bytes.len() && (bytes[body_start] == b'\r' || bytes[body_start] == b'\n') {
        body_start += 1;
        if bytes[body_start - 1] == b'\n' {
            break;
        }
    }
    let mut lines = header.lines().enumerate();
    if lines.next().map(|(_, l)| l.trim()) != Some("ply") {
        return Err(GeometryError::parse(path, 1, "PLY files start with 'ply'"));
    }
    let mut binary = None;
    let mut elements: Vec<Element> = Vec::new();
    for (i, line) in lines {
        let t: Vec<&str> = line.split_whitespace().collect();
        let bad = |m: &str| GeometryError::parse(path, i + 1, m.to_string());
        match t.first().copied() {
            Some("format") => {
                binary = Some(match t.get(1).copied() {
                    Some("ascii") => false,
                    Some("binary_little_endian") => true,
                    Some(f) => return Err(bad(&format!("unsupported PLY format '{f}'"))),
                    None => return Err(bad("format needs a value")),
                })
            }
            Some("element") => {
                let name = t.get(1).ok_or_else(|| bad("element needs a name"))?.to_string();
                if elements.iter().any(|e| e.name == name) {
                    return Err(bad(&format!("a second '{name}' element")));
                }
                let count = t.get(2).and_then(|c| c.parse().ok()).ok_or_else(|| bad("element needs a count"))?;
                elements.push(Element { name, count, props: Vec::new() });
            }
            Some("property") => {
                let e = elements.last_mut().ok_or_else(|| bad("property before any element"))?;
                let p = if t.get(1) == Some(&"list") {
                    let c = t.get(2).and_then(|s| Scalar::parse(s)).ok_or_else(|| bad("bad list count type"))?;
                    let v = t.get(3).and_then(|s| Scalar::parse(s)).ok_or_else(|| bad("bad list item type"))?;
                    Property::List(t.get(4).unwrap_or(&"").to_string(), c, v)
                } else {
                    let s = t.get(1).and_then(|s| Scalar::parse(s)).ok_or_else(|| bad("bad property type"))?;
                    Property::Scalar(t.get(2).unwrap_or(&"").to_string(), s)
                };
                e.props.push(p);
            }
            _ => {}
        }
    }
    let binary = binary.ok_or_else(|| GeometryError::invalid(path, "PLY header has no format line"))?;
    let mut out = PlyData::default();
    let mut cursor = body_start;
    let mut words = if binary {
        None
    } else {
        Some(
            std::str::from_utf8(&bytes[body_start..])
                .map_err(|_| GeometryError::invalid(path, "ASCII PLY body is not text"))?
                .split_ascii_whitespace(),
        )
    };
    let truncated =
        |what: &str| GeometryError::invalid(path, format!("truncated PLY: data ends inside the {what} element"));
    let mut next = |ty: Scalar, what: &str| -> Result<f64> {
        match &mut words {
            Some(w) => w
                .next()
                .ok_or_else(|| truncated(what))?
                .parse::<f64>()
                .map_err(|_| GeometryError::invalid(path, format!("bad number in the {what} element"))),
            None => {
                let n = ty.size();
                let b = bytes.get(cursor..cursor + n).ok_or_else(|| truncated(what))?;
                cursor += n;
                Ok(ty.read(b))
            }
        }
    };
    // Where an item is, for messages: ASCII PLY has one item per line after the header.
    let header_lines = bytes[..body_start].iter().filter(|&&b| b == b'\n').count();
    let mut items_before = 0usize;
    let mut face_start = 0usize;
    let mut face_item = Vec::new(); // the face item of each triangle
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let is_face = e.name == "face";
        let idx = |n: &str| e.props.iter().position(|p| matches!(p, Property::Scalar(m, _) if m == n));
        let xyz = [idx("x"), idx("y"), idx("z")];
        let nxyz = [idx("nx"), idx("ny"), idx("nz")];
        if is_vertex && xyz.iter().any(Option::is_none) {
            return Err(GeometryError::invalid(path, "vertex element lacks x, y or z"));
        }
        // Every item takes at least one byte: a count past the data is refused before allocating.
        if e.count > bytes.len().saturating_sub(body_start) {
            return Err(GeometryError::invalid(
                path,
                format!("element '{}' claims {} items in {} bytes of data", e.name, e.count, bytes.len() - body_start),
            ));
        }
        let has_normals = is_vertex && nxyz.iter().all(Option::is_some);
        if has_normals {
            out.normals = Some(Vec::with_capacity(e.count));
        }
        let mut vals = vec![0.0f64; e.props.len()];
        for item in 0..e.count {
            let at = || item_at(&e.name, item, items_before, header_lines, binary);
            for (k, p) in e.props.iter().enumerate() {
                match p {
                    Property::Scalar(_, s) => vals[k] = next(*s, &e.name)?,
                    Property::List(name, c, v) => {
                        let count = next(*c, &e.name)?;
                        if !(count >= 0.0 && count.fract() == 0.0) {
                            return Err(GeometryError::invalid(path, format!("{}: list length {count}", at())));
                        }
                        let n = count as usize;
                        let indices = is_face && (name == "vertex_indices" || name == "vertex_index");
                        let mut poly = Vec::with_capacity(n.min(64));
                        for _ in 0..n {
                            let x = next(*v, &e.name)?;
                            // A vertex index is a whole number in 0..2³²; `as u32` would make −1 or NaN vertex 0.
                            if indices && !(x >= 0.0 && x.fract() == 0.0 && x <= u32::MAX as f64) {
                                return Err(GeometryError::invalid(
                                    path,
                                    format!("{}: vertex index {x} is not a whole number ≥ 0", at()),
                                ));
                            }
                            poly.push(x as u32);
                        }
                        if indices {
                            if n < 3 {
                                return Err(GeometryError::invalid(
                                    path,
                                    format!("{}: a face with {n} vertices", at()),
                                ));
                            }
                            for j in 1..n - 1 {
                                out.faces.push([poly[0], poly[j], poly[j + 1]]);
                                face_item.push(item);
                            }
                        }
                    }
                }
            }
            if is_vertex {
                let g = |i: [Option<usize>; 3]| {
                    Vec3::new(vals[i[0].unwrap()] as f32, vals[i[1].unwrap()] as f32, vals[i[2].unwrap()] as f32)
                };
                let p = g(xyz);
                if !p.is_finite() || has_normals && !g(nxyz).is_finite() {
                    return Err(GeometryError::invalid(path, "a non-finite number in the vertex element"));
                }
                out.positions.push(p);
                if let Some(n) = &mut out.normals {
                    n.push(g(nxyz));
                }
            }
        }
        if is_face {
            face_start = items_before;
        }
        items_before += e.count;
    }
    let nv = out.positions.len() as u32;
    if let Some(k) = out.faces.iter().position(|f| f.iter().any(|&i| i >= nv)) {
        let f = out.faces[k];
        let at = item_at("face", face_item[k], face_start, header_lines, binary);
        return Err(GeometryError::invalid(path, format!("{at}: {f:?} indexes past the {nv} vertices")));
    }
    Ok(out)
}

/// An item for messages: `face 12`, and its line in an ASCII file (one item per line).
fn item_at(element: &str, item: usize, items_before: usize, header_lines: usize, binary: bool) -> String {
    match binary {
        true => format!("{element} {item}"),
        false => format!("{element} {item} (line {})", header_lines + items_before + item + 1),
    }
}

/// Writes vertices (mm), optional per-vertex normals and optional triangles as binary PLY.
pub fn write_ply(path: &Path, positions: &[Vec3], normals: Option<&[Vec3]>, faces: &[[u32; 3]]) -> Result<()> {
    let mut h = format!(
        "ply\nformat binary_little_endian 1.0\ncomment twolayer, units: millimetres\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        positions.len()
    );
    if normals.is_some() {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if !faces.is_empty() {
        h.push_str(&format!("element face {}\nproperty list uchar int vertex_indices\n", faces.len()));
    }
    h.push_str("end_header\n");
    let mut b = h.into_bytes();
    for (i, p) in positions.iter().enumerate() {
        for v in p.to_array() {
            b.extend_from_slice(&v.to_le_bytes());
        }
        if let Some(n) = normals {
            for v in n[i].to_array() {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    for f in faces {
        b.push(3);
        for i in f {
            b.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    write_atomic(path, &b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_ply_has_the_declared_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.ply");
        let v = [Vec3::ZERO, Vec3::X, Vec3::Y];
        write_ply(&p, &v, Some(&[Vec3::Z; 3]), &[[0, 1, 2]]).unwrap();
        let b = std::fs::read(&p).unwrap();
        let end = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let header = std::str::from_utf8(&b[..end]).unwrap();
        assert!(
            header.contains("element vertex 3")
                && header.contains("property float nz")
                && header.contains("element face 1")
        );
        // 3 vertices × 6 floats × 4 bytes + 1 face × (1 + 3 × 4) bytes.
        assert_eq!(b.len() - end, 3 * 6 * 4 + 13);
        assert_eq!(f32::from_le_bytes(b[end + 12..end + 16].try_into().unwrap()), 0.0);
        assert_eq!(f32::from_le_bytes(b[end + 24..end + 28].try_into().unwrap()), 1.0);
        let back = read_ply(&p).unwrap();
        assert_eq!(back, PlyData { positions: v.to_vec(), normals: Some(vec![Vec3::Z; 3]), faces: vec![[0, 1, 2]] });
    }

    #[test]
    fn ascii_ply_with_extra_properties_reads_and_truncation_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.ply");
        std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 9\n1 0 0 9\n1 1 0 9\n0 1 0 9\n4 0 1 2 3\n").unwrap();
        let d = read_ply(&p).unwrap();
        assert_eq!(d.positions[2], Vec3::new(1.0, 1.0, 0.0));
        assert_eq!(d.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert!(d.normals.is_none());
        std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0\n").unwrap();
        let e = read_ply(&p).unwrap_err().to_string();
        assert!(e.contains("s.ply") && e.contains("truncated"), "{e}");
    }

    #[test]
    fn face_indices_that_are_negative_fractional_nan_or_past_the_vertices_name_their_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.ply");
        let header = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
                      element face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        // The header is 9 lines, the vertices lines 10–12, the faces lines 13–14.
        for (face, what) in [("3 0 -1 2", "-1"), ("3 0 1.5 2", "1.5"), ("3 0 nan 2", "NaN"), ("3 0 1 3", "past the 3")]
        {
            std::fs::write(&p, format!("{header}{face}\n")).unwrap();
            let e = read_ply(&p).unwrap_err().to_string();
            assert!(e.contains("f.ply") && e.contains("face 1 (line 14)") && e.contains(what), "{face}: {e}");
        }
        // Binary: −1 as a signed int names the face.
        let b = dir.path().join("b.ply");
        write_ply(&b, &[Vec3::ZERO, Vec3::X, Vec3::Y], None, &[[0, 1, 2]]).unwrap();
        let mut bytes = std::fs::read(&b).unwrap();
        let n = bytes.len();
        bytes[n - 4..].copy_from_slice(&(-1i32).to_le_bytes());
        std::fs::write(&b, &bytes).unwrap();
        let e = read_ply(&b).unwrap_err().to_string();
        assert!(e.contains("face 0") && e.contains("-1"), "{e}");
    }
}
