//! Calibrated pinhole cameras (no lens distortion), serialisable so that a capture's
//! `cameras.json` holds them.
//!
//! Conventions (OpenCV):
//! - camera axes: +x right, +y down, +z forward (the viewing direction);
//! - world → camera: `x_cam = R x_world + t` with `R` stored row-major in [`Camera::rotation`] and
//!   `t` (mm) in [`Camera::translation`]; the camera centre is `−Rᵀ t`;
//! - camera → pixels: `u = fx·x/z + cx`, `v = fy·y/z + cy`, in continuous pixel coordinates where
//!   pixel `(i, j)` covers `[i, i+1) × [j, j+1)` and has its centre at `(i + 0.5, j + 0.5)`;
//! - points with camera depth `z ≤ NEAR` (1 mm) do not project.

use glam::{DVec3, Mat3, Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// Near plane (camera depth, mm): points at or nearer than this do not project, and the
/// rasteriser clips triangles against it.
pub const NEAR: f32 = 1.0;

/// Tolerance of [`Camera::validate`] on `R Rᵀ = I` and `det R = +1`.
pub const ROTATION_TOLERANCE: f32 = 1e-3;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub name: String,
    /// Image size in pixels.
    pub width: u32,
    pub height: u32,
    /// Focal lengths and principal point, pixels.
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// World → camera rotation `R`, row-major (`rotation[i]` is row `i`).
    pub rotation: [[f32; 3]; 3],
    /// World → camera translation `t` (mm): `x_cam = R x_world + t`.
    pub translation: [f32; 3],
}

impl Camera {
    /// A camera at `eye` looking at `target`, with the image's upward direction as close to the
    /// world `up` (y up in this project) as the viewing direction allows.
    ///
    /// Camera axes follow OpenCV: +z forward (`target − eye`), +x right (`forward × up`), +y down
    /// (`forward × right`), so `R` has rows `[right, down, forward]` and `det R = +1`. Pixels are
    /// square (`fx = fy = (height / 2) / tan(vertical_fov / 2)`) and the principal point is the
    /// image centre `(width / 2, height / 2)`, so `target` projects there.
    ///
    /// When `up` is (nearly) parallel to the viewing direction (a camera straight above or below
    /// its target), the world axis least parallel to the viewing direction (x first, then y, z)
    /// stands in for it.
    ///
    /// Panics when `eye` and `target` coincide, a value is not finite, or the field of view is
    /// not in (0°, 180°).
    pub fn look_at(
        name: impl Into<String>,
        eye: Vec3,
        target: Vec3,
        up: Vec3,
        width: u32,
        height: u32,
        vertical_fov_deg: f32,
    ) -> Camera {
        let (e, t, u) = (eye.as_dvec3(), target.as_dvec3(), up.as_dvec3());
        assert!(e.is_finite() && t.is_finite() && u.is_finite(), "Camera::look_at: non-finite eye, target or up");
        assert!(
            vertical_fov_deg > 0.0 && vertical_fov_deg < 180.0,
            "Camera::look_at: vertical field of view {vertical_fov_deg}° is not in (0°, 180°)"
        );
        let forward = t - e;
        assert!(forward.length() > 0.0, "Camera::look_at: eye and target coincide at {eye}");
        let f = forward.normalize();
        let u = u.normalize_or_zero();
        let mut right = f.cross(u);
        if right.length() < 1e-6 {
            let axes = [DVec3::X, DVec3::Y, DVec3::Z];
            let best = axes.into_iter().min_by(|a, b| a.dot(f).abs().total_cmp(&b.dot(f).abs())).unwrap();
            right = f.cross(best);
        }
        let right = right.normalize();
        let down = f.cross(right);
        let rows = [right, down, f];
        let tr = -DVec3::new(rows[0].dot(e), rows[1].dot(e), rows[2].dot(e));
        let focal = 0.5 * height as f64 / (0.5 * (vertical_fov_deg as f64).to_radians()).tan();
        Camera {
            name: name.into(),
            width,
            height,
            fx: focal as f32,
            fy: focal as f32,
            cx: 0.5 * width as f32,
            cy: 0.5 * height as f32,
            rotation: rows.map(|r| r.as_vec3().to_array()),
            translation: tr.as_vec3().to_array(),
        }
    }

    /// `R` as a matrix (world → camera).
    /// The same view with `n × n` pixels for each pixel (focal lengths and principal point × `n`):
    /// pixel `(x, y)` covers the finer pixels `n x .. n x + n − 1`, `n y .. n y + n − 1`.
    pub fn finer(&self, n: u32) -> Camera {
        let s = n as f32;
        Camera {
            width: self.width * n,
            height: self.height * n,
            fx: self.fx * s,
            fy: self.fy * s,
            cx: self.cx * s,
            cy: self.cy * s,
            ..self.clone()
        }
    }

    pub fn rotation_matrix(&self) -> Mat3 {
        Mat3::from_cols_array_2d(&self.rotation).transpose()
    }

    /// `t` as a vector (mm).
    pub fn translation_vector(&self) -> Vec3 {
        Vec3::from_array(self.translation)
    }

    /// The intrinsic matrix `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn intrinsic_matrix(&self) -> Mat3 {
        Mat3::from_cols(Vec3::new(self.fx, 0.0, 0.0), Vec3::new(0.0, self.fy, 0.0), Vec3::new(self.cx, self.cy, 1.0))
    }

    /// Camera centre in world coordinates, `−Rᵀ t`.
    pub fn centre(&self) -> Vec3 {
        -(self.rotation_matrix().transpose() * self.translation_vector())
    }

    /// Unit viewing direction (camera +z) in world coordinates: row 2 of `R`.
    pub fn forward(&self) -> Vec3 {
        Vec3::from_array(self.rotation[2])
    }

    /// `R p + t`.
    pub fn world_to_camera(&self, p: Vec3) -> Vec3 {
        self.rotation_matrix() * p + self.translation_vector()
    }

    /// `Rᵀ (q − t)`.
    pub fn camera_to_world(&self, q: Vec3) -> Vec3 {
        self.rotation_matrix().transpose() * (q - self.translation_vector())
    }

    /// Pixel coordinates and camera depth `z` (mm) of a world point; `None` when `z ≤ NEAR` (or
    /// not finite). The pixel position may lie outside the image (see [`Camera::in_image`]).
    pub fn project(&self, p: Vec3) -> Option<(Vec2, f32)> {
        let q = self.world_to_camera(p);
        if !q.is_finite() || q.z <= NEAR {
            return None;
        }
        Some((Vec2::new(self.fx * q.x / q.z + self.cx, self.fy * q.y / q.z + self.cy), q.z))
    }

    /// Whether a pixel position lies inside the image, `[0, width) × [0, height)`.
    pub fn in_image(&self, px: Vec2) -> bool {
        px.x >= 0.0 && px.y >= 0.0 && px.x < self.width as f32 && px.y < self.height as f32
    }

    /// Unit world-space direction of the ray from the camera centre through a pixel position.
    pub fn pixel_ray(&self, px: Vec2) -> Vec3 {
        let d = Vec3::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy, 1.0);
        (self.rotation_matrix().transpose() * d).normalize()
    }

    /// The world point seen at a pixel position at camera depth `depth` (mm, camera z — not the
    /// distance along the ray).
    pub fn unproject(&self, px: Vec2, depth: f32) -> Vec3 {
        let q = Vec3::new((px.x - self.cx) / self.fx * depth, (px.y - self.cy) / self.fy * depth, depth);
        self.camera_to_world(q)
    }

    /// Checks positive image size and focal lengths, finite intrinsics and extrinsics, and a
    /// rotation that is orthonormal with determinant +1 (tolerance [`ROTATION_TOLERANCE`]).
    pub fn validate(&self) -> std::result::Result<(), String> {
        let who = format!("camera {:?}", self.name);
        if self.width == 0 || self.height == 0 {
            return Err(format!("{who}: image size must be positive, got {} × {}", self.width, self.height));
        }
        if !(self.fx.is_finite() && self.fy.is_finite() && self.fx > 0.0 && self.fy > 0.0) {
            return Err(format!(
                "{who}: focal lengths must be positive and finite, got fx = {}, fy = {}",
                self.fx, self.fy
            ));
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return Err(format!("{who}: principal point must be finite, got ({}, {})", self.cx, self.cy));
        }
        if !self.translation.iter().all(|v| v.is_finite()) {
            return Err(format!("{who}: translation must be finite, got {:?}", self.translation));
        }
        if !self.rotation.iter().flatten().all(|v| v.is_finite()) {
            return Err(format!("{who}: rotation must be finite, got {:?}", self.rotation));
        }
        let r = self.rotation_matrix();
        let e = r * r.transpose() - Mat3::IDENTITY;
        let err = e.to_cols_array().iter().fold(0.0f32, |a, v| a.max(v.abs()));
        if err > ROTATION_TOLERANCE {
            return Err(format!(
                "{who}: rotation is not orthonormal: max |R Rᵀ − I| = {err:.3e} (tolerance {ROTATION_TOLERANCE:.0e})"
            ));
        }
        let det = r.determinant();
        if (det - 1.0).abs() > ROTATION_TOLERANCE {
            return Err(format!(
                "{who}: rotation has determinant {det:.6}, expected +1 (a reflection is not a rotation)"
            ));
        }
        Ok(())
    }
}

/// Cameras in rings around the vertical (y) axis through `target`, all looking at the target with
/// world up +y: ring `r` is at height `target.y + rings[r].0` and horizontal radius `rings[r].1`
/// (mm) and holds `per_ring` cameras evenly spaced in azimuth, odd rings offset by half a step.
/// Azimuth is measured from +z towards +x, so the first camera of ring 0 sits on the +z side (in
/// front of a subject facing +z). Names run "cam00", "cam01", ... ring by ring.
///
/// A ring of radius 0 puts cameras straight above or below the target (see [`Camera::look_at`]
/// for their image orientation); radius and height offset both 0 panics.
pub fn camera_rings(
    target: Vec3,
    rings: &[(f32, f32)],
    per_ring: usize,
    width: u32,
    height: u32,
    vertical_fov_deg: f32,
) -> Vec<Camera> {
    let mut out = Vec::with_capacity(rings.len() * per_ring);
    let step = std::f64::consts::TAU / per_ring.max(1) as f64;
    for (r, &(dy, radius)) in rings.iter().enumerate() {
        let offset = if r % 2 == 1 { 0.5 } else { 0.0 };
        for k in 0..per_ring {
            let a = (k as f64 + offset) * step;
            let eye = target.as_dvec3() + DVec3::new(radius as f64 * a.sin(), dy as f64, radius as f64 * a.cos());
            let name = format!("cam{:02}", out.len());
            out.push(Camera::look_at(name, eye.as_vec3(), target, Vec3::Y, width, height, vertical_fov_deg));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_axes_follow_opencv() {
        // Looking down −z with y up: camera x = world +x, camera y (down) = world −y.
        let c = Camera::look_at("c", Vec3::new(0.0, 0.0, 500.0), Vec3::ZERO, Vec3::Y, 64, 48, 60.0);
        let r = c.rotation_matrix();
        assert!((r * Vec3::X - Vec3::X).length() < 1e-6);
        assert!((r * Vec3::Y + Vec3::Y).length() < 1e-6);
        assert!((r * Vec3::Z + Vec3::Z).length() < 1e-6);
        // A point up and to the right appears up (smaller v) and right (larger u).
        let (px, _) = c.project(Vec3::new(10.0, 10.0, 0.0)).unwrap();
        assert!(px.x > 32.0 && px.y < 24.0, "{px}");
        assert!((c.fy - 24.0 / 30f32.to_radians().tan()).abs() < 1e-3);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn look_at_straight_down_falls_back_to_another_up() {
        let c = Camera::look_at("top", Vec3::new(0.0, 1000.0, 0.0), Vec3::ZERO, Vec3::Y, 32, 32, 40.0);
        assert!(c.validate().is_ok(), "{:?}", c.validate());
        assert!((c.forward() + Vec3::Y).length() < 1e-6);
        let (px, z) = c.project(Vec3::ZERO).unwrap();
        assert!((px - Vec2::splat(16.0)).length() < 1e-4 && (z - 1000.0).abs() < 1e-3);
    }

    #[test]
    fn points_behind_the_near_plane_do_not_project() {
        let c = Camera::look_at("c", Vec3::ZERO, Vec3::new(0.0, 0.0, -1.0), Vec3::Y, 8, 8, 90.0);
        assert!(c.project(Vec3::new(0.0, 0.0, -0.5)).is_none());
        assert!(c.project(Vec3::new(0.0, 0.0, 1.0)).is_none());
        assert!(c.project(Vec3::new(0.0, 0.0, -1.5)).is_some());
    }
}
