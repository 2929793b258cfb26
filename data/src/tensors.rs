//! Named tensors in safetensors files (readable from Python: `safetensors.numpy.load_file`).

use crate::error::{DataError, Result};
use half::f16;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use std::collections::BTreeMap;
use std::path::Path;

/// A host tensor: element type, shape, little-endian bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

impl HostTensor {
    pub fn f32(shape: &[usize], v: &[f32]) -> Self {
        assert_eq!(shape.iter().product::<usize>(), v.len());
        HostTensor { dtype: Dtype::F32, shape: shape.to_vec(), bytes: v.iter().flat_map(|x| x.to_le_bytes()).collect() }
    }
    pub fn f16(shape: &[usize], v: &[f32]) -> Self {
        assert_eq!(shape.iter().product::<usize>(), v.len());
        HostTensor {
            dtype: Dtype::F16,
            shape: shape.to_vec(),
            bytes: v.iter().flat_map(|x| f16::from_f32(*x).to_le_bytes()).collect(),
        }
    }
    pub fn u8(shape: &[usize], v: Vec<u8>) -> Self {
        assert_eq!(shape.iter().product::<usize>(), v.len());
        HostTensor { dtype: Dtype::U8, shape: shape.to_vec(), bytes: v }
    }

    /// Values as f32 (u8 as 0…255, f16 widened).
    pub fn to_f32(&self) -> Vec<f32> {
        match self.dtype {
            Dtype::F32 => self.bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect(),
            Dtype::F16 => self.bytes.chunks_exact(2).map(|b| f16::from_le_bytes([b[0], b[1]]).to_f32()).collect(),
            Dtype::U8 => self.bytes.iter().map(|&b| b as f32).collect(),
            d => panic!("unsupported dtype {d:?}"),
        }
    }

    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
}

pub type TensorMap = BTreeMap<String, HostTensor>;

pub fn write_tensors(path: &Path, tensors: &TensorMap) -> Result<()> {
    write_tensors_with_metadata(path, tensors, None)
}

/// [`write_tensors`] with the file's string metadata (`__metadata__`).
pub fn write_tensors_with_metadata(
    path: &Path,
    tensors: &TensorMap,
    metadata: Option<std::collections::HashMap<String, String>>,
) -> Result<()> {
    let views: Vec<(&str, TensorView)> = tensors
        .iter()
        .map(|(k, t)| {
            (k.as_str(), TensorView::new(t.dtype, t.shape.clone(), &t.bytes).expect("consistent host tensor"))
        })
        .collect();
    let bytes =
        safetensors::serialize(views, metadata).map_err(|e| DataError::invalid(path, format!("safetensors: {e}")))?;
    Ok(geometry::io::write_atomic(path, &bytes)?)
}

pub fn read_tensors(path: &Path) -> Result<TensorMap> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| DataError::invalid(path, format!("not a safetensors file: {e}")))?;
    let mut out = TensorMap::new();
    for name in st.names() {
        let t = st.tensor(name).map_err(|e| DataError::invalid(path, format!("tensor '{name}': {e}")))?;
        if !matches!(t.dtype(), Dtype::F32 | Dtype::F16 | Dtype::U8) {
            return Err(DataError::invalid(path, format!("tensor '{name}' has unsupported dtype {:?}", t.dtype())));
        }
        out.insert(
            name.to_string(),
            HostTensor { dtype: t.dtype(), shape: t.shape().to_vec(), bytes: t.data().to_vec() },
        );
    }
    Ok(out)
}

/// Checks a safetensors file without reading its data: the header parses, every tensor's byte
/// range matches its dtype and shape, and the file is as long as the header says (a truncated
/// or padded file is refused, naming it).
pub fn check_header(path: &Path) -> Result<()> {
    use std::io::Read;
    let bad = |msg: String| DataError::invalid(path, msg);
    let mut f = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let len = f.metadata().map_err(|e| DataError::io(path, e))?.len();
    let mut n = [0u8; 8];
    f.read_exact(&mut n).map_err(|_| bad(format!("{len} bytes: too short for a safetensors header")))?;
    let n = u64::from_le_bytes(n);
    if n > 100_000_000 || 8 + n > len {
        return Err(bad(format!("header of {n} bytes in a file of {len} (truncated?)")));
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header).map_err(|e| DataError::io(path, e))?;
    let header: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&header).map_err(|e| bad(format!("unreadable safetensors header: {e}")))?;
    let mut end = 0u64;
    for (name, info) in header.iter().filter(|(k, _)| k.as_str() != "__metadata__") {
        let width: u64 = match info["dtype"].as_str() {
            Some("F32") => 4,
            Some("F16") => 2,
            Some("U8") => 1,
            other => return Err(bad(format!("tensor '{name}' has unsupported dtype {other:?}"))),
        };
        let shape: Option<Vec<u64>> = info["shape"].as_array().and_then(|a| a.iter().map(|v| v.as_u64()).collect());
        let offsets: Option<Vec<u64>> =
            info["data_offsets"].as_array().and_then(|a| a.iter().map(|v| v.as_u64()).collect());
        let (Some(shape), Some(offsets)) = (shape, offsets) else {
            return Err(bad(format!("tensor '{name}': no shape or data offsets")));
        };
        let size = shape.iter().try_fold(width, |a, &d| a.checked_mul(d));
        if offsets.len() != 2 || offsets[0] > offsets[1] || size != Some(offsets[1] - offsets[0]) {
            return Err(bad(format!("tensor '{name}': data offsets {offsets:?} do not hold shape {shape:?}")));
        }
        end = end.max(offsets[1]);
    }
    if 8 + n + end != len {
        return Err(bad(format!("{len} bytes where the header describes {} (truncated?)", 8 + n + end)));
    }
    Ok(())
}

/// A tensor that must be present with the given shape.
pub fn expect<'a>(map: &'a TensorMap, name: &str, shape: &[usize], path: &Path) -> Result<&'a HostTensor> {
    let t = map.get(name).ok_or_else(|| DataError::invalid(path, format!("tensor '{name}' is missing")))?;
    if t.shape != shape {
        return Err(DataError::invalid(path, format!("tensor '{name}' has shape {:?}, expected {shape:?}", t.shape)));
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_truncated_or_padded_file_fails_the_header_check() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.safetensors");
        let mut m = TensorMap::new();
        m.insert("a".into(), HostTensor::f32(&[3, 5], &[0.5; 15]));
        m.insert("b".into(), HostTensor::u8(&[7], vec![1; 7]));
        write_tensors(&p, &m).unwrap();
        check_header(&p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        for (cut, what) in [(bytes.len() - 1, "truncated"), (4, "too short"), (20, "truncated")] {
            std::fs::write(&p, &bytes[..cut]).unwrap();
            let e = check_header(&p).unwrap_err().to_string();
            assert!(e.contains("t.safetensors") && e.contains(what), "cut at {cut}: {e}");
        }
        let mut padded = bytes.clone();
        padded.push(0);
        std::fs::write(&p, &padded).unwrap();
        assert!(check_header(&p).unwrap_err().to_string().contains("truncated?"));
        // A header whose offsets do not hold the shape.
        let text = String::from_utf8_lossy(&bytes).replacen("[3,5]", "[3,6]", 1);
        std::fs::write(&p, text.as_bytes()).unwrap();
        assert!(check_header(&p).unwrap_err().to_string().contains("do not hold shape"));
    }

    #[test]
    fn tensors_round_trip_in_every_dtype() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.safetensors");
        let mut m = TensorMap::new();
        m.insert("a".into(), HostTensor::f32(&[2, 2], &[1.0, -2.5, 3.0, 4.0]));
        m.insert("b".into(), HostTensor::f16(&[3], &[0.5, -1.0, 1024.0]));
        m.insert("c".into(), HostTensor::u8(&[2], vec![0, 255]));
        write_tensors(&p, &m).unwrap();
        let back = read_tensors(&p).unwrap();
        assert_eq!(back, m);
        assert_eq!(back["b"].to_f32(), vec![0.5, -1.0, 1024.0]);
        assert!(expect(&back, "a", &[4], &p).unwrap_err().to_string().contains("shape [2, 2]"));
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        /// A tensor of a random dtype (f32, f16, u8) and shape (rank 0–4, up to 6 per axis).
        fn tensors() -> impl Strategy<Value = HostTensor> {
            (prop::collection::vec(0usize..6, 0..4), 0u8..3).prop_flat_map(|(shape, kind)| {
                let n: usize = shape.iter().product();
                prop::collection::vec(-1e4f32..1e4, n).prop_map(move |v| match kind {
                    0 => HostTensor::f32(&shape, &v),
                    1 => HostTensor::f16(&shape, &v),
                    _ => HostTensor::u8(&shape, v.iter().map(|x| x.abs() as u8).collect()),
                })
            })
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(48))]

            /// Named tensors read back from their safetensors file as written, byte for byte.
            #[test]
            fn safetensors_frames_round_trip(map in prop::collection::btree_map("[a-z_.]{1,12}", tensors(), 0..8)) {
                let dir = tempfile::tempdir().unwrap();
                let p = dir.path().join("frame.safetensors");
                write_tensors(&p, &map).unwrap();
                check_header(&p).unwrap();
                prop_assert_eq!(read_tensors(&p).unwrap(), map);
            }
        }
    }
}
