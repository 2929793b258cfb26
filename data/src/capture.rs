//! The capture folder: what a multi-camera rig records, in a layout a real capture can follow too.
//!
//! ```text
//! CAPTURE/
//!   capture.json                 format, units ("mm"), fps, frame count, image size, camera names,
//!                                label names, keypoint names (and which lie on the surface)
//!   cameras.json                 calibrated pinhole cameras (geometry::camera::Camera, mm)
//!   images/<camera>/<frame>.png  RGB, 8 bit          (<frame> = 6 digits, 000000 …); or .jpg
//!                                or .jpeg, one extension for the whole capture
//!   segmentation/<camera>/<frame>.png  8-bit labels (capture.json "labels"); PNG only (lossless)
//!   keypoints2d/<frame>.json     {"<camera>": [[x, y, visible], …]}  pixels, keypoint order
//!   keypoints3d/<frame>.json     [[x, y, z], …]  mm (triangulated / detected)
//!   scans/<frame>.ply            fused 3-D reconstruction, points (+ normals), mm
//!   gt/                          synthetic captures only: ground truth, never read by the pipeline
//! ```
//! [`Capture::open`] validates all of it and names the first problem it finds.

use crate::error::{DataError, Result};
use crate::image::{Image8, READ_EXTENSIONS};
use geometry::Vec3;
use geometry::camera::Camera;
use geometry::ply::{PlyData, read_ply};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const FORMAT: &str = "twolayer-capture";

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CaptureMeta {
    pub format: String,
    pub version: u32,
    pub units: String,
    pub fps: f32,
    pub num_frames: usize,
    pub image_width: u32,
    pub image_height: u32,
    pub cameras: Vec<String>,
    pub labels: BTreeMap<u8, String>,
    pub keypoint_names: Vec<String>,
    /// Whether each keypoint lies on the surface (face landmarks) or inside the body (joints).
    pub keypoint_on_surface: Vec<bool>,
    /// True for the project's synthetic captures (which carry `gt/`).
    pub synthetic: bool,
    pub source: String,
}

/// A validated capture folder.
#[derive(Clone, Debug)]
pub struct Capture {
    pub root: PathBuf,
    pub meta: CaptureMeta,
    pub cameras: Vec<Camera>,
    /// Extension of the RGB images, one of [`READ_EXTENSIONS`] ("png", "jpg", "jpeg"),
    /// found by [`Capture::open`].
    pub image_extension: &'static str,
}

pub fn frame_name(frame: usize) -> String {
    format!("{frame:06}")
}

pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| DataError::invalid(path, format!("invalid JSON: {e}")))
}

pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let text = serde_json::to_string(value).map_err(|e| DataError::invalid(path, e.to_string()))?;
    Ok(geometry::io::write_atomic(path, text.as_bytes())?)
}

impl Capture {
    pub fn image_path(&self, camera: usize, frame: usize) -> PathBuf {
        self.root.join("images").join(&self.meta.cameras[camera]).join(format!(
            "{}.{}",
            frame_name(frame),
            self.image_extension
        ))
    }
    pub fn segmentation_path(&self, camera: usize, frame: usize) -> PathBuf {
        self.root.join("segmentation").join(&self.meta.cameras[camera]).join(format!("{}.png", frame_name(frame)))
    }
    pub fn keypoints2d_path(&self, frame: usize) -> PathBuf {
        self.root.join("keypoints2d").join(format!("{}.json", frame_name(frame)))
    }
    pub fn keypoints3d_path(&self, frame: usize) -> PathBuf {
        self.root.join("keypoints3d").join(format!("{}.json", frame_name(frame)))
    }
    pub fn scan_path(&self, frame: usize) -> PathBuf {
        self.root.join("scans").join(format!("{}.ply", frame_name(frame)))
    }

    /// Opens and validates a capture folder: metadata, cameras, and for every frame and camera
    /// an image (PNG or JPEG, the same extension throughout) and a segmentation (PNG) of the
    /// declared size, keypoints and a scan, with no gaps.
    pub fn open(root: &Path) -> Result<Capture> {
        if !root.is_dir() {
            return Err(DataError::invalid(root, "capture folder does not exist"));
        }
        let meta: CaptureMeta = read_json(&root.join("capture.json"))?;
        let meta_path = root.join("capture.json");
        if meta.format != FORMAT {
            return Err(DataError::invalid(&meta_path, format!("format is '{}', expected '{FORMAT}'", meta.format)));
        }
        if meta.units != "mm" {
            return Err(DataError::invalid(
                &meta_path,
                format!("units are '{}'; twolayer captures are in mm", meta.units),
            ));
        }
        if meta.num_frames == 0 || meta.cameras.is_empty() {
            return Err(DataError::invalid(&meta_path, "a capture needs at least one frame and one camera"));
        }
        if meta.keypoint_names.len() != meta.keypoint_on_surface.len() {
            return Err(DataError::invalid(&meta_path, "keypoint_names and keypoint_on_surface differ in length"));
        }
        let cam_path = root.join("cameras.json");
        let cameras: Vec<Camera> = read_json(&cam_path)?;
        for name in &meta.cameras {
            if !cameras.iter().any(|c| &c.name == name) {
                return Err(DataError::invalid(&cam_path, format!("camera '{name}' of capture.json is missing")));
            }
        }
        // Cameras in capture.json's order.
        let cameras: Vec<Camera> =
            meta.cameras.iter().map(|n| cameras.iter().find(|c| &c.name == n).unwrap().clone()).collect();
        for c in &cameras {
            c.validate().map_err(|m| DataError::invalid(&cam_path, format!("camera '{}': {m}", c.name)))?;
            if (c.width, c.height) != (meta.image_width, meta.image_height) {
                return Err(DataError::invalid(
                    &cam_path,
                    format!(
                        "camera '{}' is {}×{}, capture.json says {}×{}",
                        c.name, c.width, c.height, meta.image_width, meta.image_height
                    ),
                ));
            }
        }
        let first = root.join("images").join(&meta.cameras[0]);
        let image_extension = image_extension(&first)?;
        let cap = Capture { root: root.to_path_buf(), meta, cameras, image_extension };
        for (kind, ext) in [("images", image_extension), ("segmentation", "png")] {
            for (ci, name) in cap.meta.cameras.iter().enumerate() {
                let dir = root.join(kind).join(name);
                if !dir.is_dir() {
                    return Err(DataError::invalid(&dir, format!("{kind} of camera '{name}' are missing")));
                }
                if kind == "images"
                    && let Some(other) = READ_EXTENSIONS.iter().find(|&&e| e != ext && first_frame(&dir, e).is_file())
                {
                    return Err(DataError::invalid(
                        &first_frame(&dir, other),
                        format!(
                            "the images of camera '{}' are .{ext}; a capture's images use one extension",
                            cap.meta.cameras[0]
                        ),
                    ));
                }
                check_frames(&dir, ext, cap.meta.num_frames)?;
                for f in 0..cap.meta.num_frames {
                    let p = if kind == "images" { cap.image_path(ci, f) } else { cap.segmentation_path(ci, f) };
                    let (w, h) = Image8::read_size(&p)?;
                    if (w as u32, h as u32) != (cap.meta.image_width, cap.meta.image_height) {
                        return Err(DataError::invalid(
                            &p,
                            format!(
                                "image is {w}×{h}, the capture's cameras are {}×{}",
                                cap.meta.image_width, cap.meta.image_height
                            ),
                        ));
                    }
                }
            }
        }
        for (kind, ext) in [("keypoints2d", "json"), ("keypoints3d", "json"), ("scans", "ply")] {
            check_frames(&root.join(kind), ext, cap.meta.num_frames)?;
        }
        Ok(cap)
    }

    /// The RGB image (3 channels: a gray image's value is repeated, alpha dropped).
    pub fn read_image(&self, camera: usize, frame: usize) -> Result<Image8> {
        Ok(Image8::read(&self.image_path(camera, frame))?.into_rgb())
    }

    pub fn read_segmentation(&self, camera: usize, frame: usize) -> Result<Image8> {
        let p = self.segmentation_path(camera, frame);
        let im = Image8::read(&p)?;
        if im.channels != 1 {
            return Err(DataError::invalid(&p, "a segmentation image has one channel of labels"));
        }
        Ok(im)
    }

    /// 3-D keypoints (mm), in `meta.keypoint_names` order.
    pub fn read_keypoints3d(&self, frame: usize) -> Result<Vec<Vec3>> {
        let p = self.keypoints3d_path(frame);
        let k: Vec<[f32; 3]> = read_json(&p)?;
        if k.len() != self.meta.keypoint_names.len() {
            return Err(DataError::invalid(
                &p,
                format!("{} keypoints, capture.json names {}", k.len(), self.meta.keypoint_names.len()),
            ));
        }
        if let Some(i) = k.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(DataError::invalid(&p, format!("keypoint {i} is not finite: {:?}", k[i])));
        }
        Ok(k.into_iter().map(Vec3::from_array).collect())
    }

    /// 2-D keypoints per camera: (x, y, visible).
    pub fn read_keypoints2d(&self, frame: usize) -> Result<Vec<Vec<(f32, f32, bool)>>> {
        let p = self.keypoints2d_path(frame);
        let m: BTreeMap<String, Vec<(f32, f32, bool)>> = read_json(&p)?;
        let n = self.meta.keypoint_names.len();
        self.meta
            .cameras
            .iter()
            .map(|c| {
                let k = m.get(c).ok_or_else(|| DataError::invalid(&p, format!("no keypoints for camera '{c}'")))?;
                if k.len() != n {
                    return Err(DataError::invalid(
                        &p,
                        format!("camera '{c}': {} keypoints, capture.json names {n}", k.len()),
                    ));
                }
                if let Some(i) = k.iter().position(|(x, y, _)| !x.is_finite() || !y.is_finite()) {
                    return Err(DataError::invalid(&p, format!("camera '{c}': keypoint {i} is not finite")));
                }
                Ok(k.clone())
            })
            .collect()
    }

    pub fn read_scan(&self, frame: usize) -> Result<PlyData> {
        let p = self.scan_path(frame);
        let s = read_ply(&p)?;
        if s.positions.is_empty() {
            return Err(DataError::invalid(&p, "the scan has no points"));
        }
        Ok(s)
    }
}

fn first_frame(dir: &Path, ext: &str) -> PathBuf {
    dir.join(format!("{}.{ext}", frame_name(0)))
}

/// The images' extension, from the first camera's first frame: `png`, `jpg` or `jpeg`. With
/// none there, `png` (the frame check then reports the missing folder or frame).
fn image_extension(dir: &Path) -> Result<&'static str> {
    let found: Vec<&'static str> = READ_EXTENSIONS.into_iter().filter(|e| first_frame(dir, e).is_file()).collect();
    match found[..] {
        [] => Ok("png"),
        [e] => Ok(e),
        _ => Err(DataError::invalid(
            dir,
            format!(
                "frame {} is there as {}; a capture's images use one extension",
                frame_name(0),
                found.iter().map(|e| format!(".{e}")).collect::<Vec<_>>().join(" and ")
            ),
        )),
    }
}

/// The folder must hold exactly `<000000..n>.ext`.
fn check_frames(dir: &Path, ext: &str, n: usize) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    // The frames present, in order (never a table of `n` entries: `n` comes from capture.json).
    let mut have = Vec::new();
    for e in entries {
        let e = e.map_err(|e| DataError::io(dir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(&format!(".{ext}")) else { continue };
        let Ok(f) = stem.parse::<usize>() else { continue };
        if f >= n {
            return Err(DataError::invalid(dir, format!("frame {name} is past the capture's {n} frames")));
        }
        have.push(f);
    }
    have.sort_unstable();
    have.dedup();
    // The first frame number absent from 0..n: where the sorted list leaves its index, or its end.
    let missing = have.iter().enumerate().find(|&(i, &f)| f != i).map_or(have.len(), |(i, _)| i);
    if missing < n {
        let after = if missing > 0 { format!(" (after frame {})", frame_name(missing - 1)) } else { String::new() };
        return Err(DataError::invalid(dir, format!("frame gap: {}.{ext} is missing{after}", frame_name(missing))));
    }
    Ok(())
}
