//! `twolayer drive`: the avatar driven live, one frame at a time — a pose arrives (from a BVH
//! clip, or a line of text on a reader such as stdin), the temporal CNN maps the window of recent
//! poses to the clothing latent, both decoders, LBS, the view rays and AO of the posed layers
//! ([`crate::drive::animate::PoseDrivenAvatar`]), the textured two-layer render into one camera, and the frame
//! goes out (raw RGB to a writer such as stdout, for ffmpeg or a viewer, or PNGs), with every
//! stage timed per frame.
//!
//! A pose line is `3 + 3·J` numbers separated by spaces or commas: the root's displacement from
//! its rest position (mm), then each joint's local rotation as axis × angle (radians), in rig
//! order (root first; `J` = 31 for the bundled `cmu_mb` rig: 96 numbers). Blank lines and lines
//! starting with `#` are skipped.
//!
//! The camera orbits the subject (3.2 m from its root) once every `orbit_frames` frames (the
//! clip's length for a BVH, as `animate` does; 0: fixed in front).

use crate::drive::animate::{PoseClip, PoseDrivenAvatar, orbit};
use crate::run::error::TrainError;
use crate::score::render::all_u8;
use burn::tensor::Device;
use data::image::Image8;
use geometry::Vec3;
use geometry::skeleton::Pose;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where the poses come from.
pub enum PoseSource {
    /// A BVH clip retargeted onto the run's rig.
    Bvh(PoseClip),
    /// Pose lines (see the module doc), e.g. stdin.
    Lines(Box<dyn BufRead>),
}

/// Where the frames go.
pub enum FrameSink<'a> {
    /// `width × height × 3` bytes per frame, rows top to bottom.
    Raw(Box<dyn Write + 'a>),
    /// `DIR/frame_%05d.png`.
    Pngs(PathBuf),
    /// Nowhere (timing only).
    Discard,
}

/// How `twolayer drive` runs, beyond the run config.
pub struct DriveOptions {
    /// The temporal CNN's window (default: the run config's).
    pub window: Option<usize>,
    /// Frames per turn of the orbiting camera (`None`: the clip's length, 120 for lines; 0: fixed).
    pub orbit_frames: Option<usize>,
    /// Rays per vertex of the shadow's ambient occlusion (`None`: the dataset's 24). Fewer are
    /// faster and approximate the occlusion the avatar was trained with.
    pub ao_rays: Option<usize>,
}

/// Per-frame milliseconds of each stage.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct DriveTimes {
    /// Reading and retargeting (BVH) or parsing (lines) the pose.
    pub pose: Vec<f64>,
    /// The temporal CNN: pose window → clothing latent.
    pub temporal_cnn: Vec<f64>,
    /// Both decoders, LBS, the view rays and AO (the sum of the next three).
    pub decode: Vec<f64>,
    /// The geometry decode (both decoders, zero rays) and LBS.
    pub decode_geometry: Vec<f64>,
    /// The posed layers' view rays and ambient occlusion (ray-cast on the CPU).
    pub view_rays_and_ao: Vec<f64>,
    /// The view-dependent decode (both decoders again, with the rays) and the shadows.
    pub decode_views: Vec<f64>,
    /// The two-layer render into the camera.
    pub render: Vec<f64>,
    /// Writing the frame to the sink.
    pub output: Vec<f64>,
    /// The whole frame, pose to output.
    pub total: Vec<f64>,
}

/// What `twolayer drive` did: the frames, their size and each stage's per-frame times.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DriveReport {
    /// Frames driven.
    pub frames: usize,
    /// Frame width (pixels).
    pub width: usize,
    /// Frame height (pixels).
    pub height: usize,
    /// The temporal CNN's pose window length L (frames).
    pub window: usize,
    /// Per-frame milliseconds of each stage.
    pub times: DriveTimes,
    /// Wall-clock seconds of the whole drive, loading included.
    pub seconds: f64,
}

/// The `q`-quantile (0…1) of `v`, by the nearest rank ([`geometry::stats::nearest_rank`]);
/// NaN for no values.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    geometry::stats::nearest_rank(&mut v.to_vec(), q)
}

impl DriveReport {
    /// One line per stage: p50 / p95 / p99 ms, and the frame rate of the median frame.
    pub fn summary(&self) -> String {
        let t = &self.times;
        let mut s = format!(
            "{} frames at {}×{} (window {}) in {:.1} s: {:.1} frames/s overall, {:.1} at the median frame\n",
            self.frames,
            self.width,
            self.height,
            self.window,
            self.seconds,
            self.frames as f64 / self.seconds.max(1e-9),
            1e3 / quantile(&t.total, 0.5)
        );
        for (name, v) in [
            ("pose", &t.pose),
            ("temporal CNN", &t.temporal_cnn),
            ("decoders + LBS + view rays + AO", &t.decode),
            ("  geometry decode + LBS", &t.decode_geometry),
            ("  view rays + AO", &t.view_rays_and_ao),
            ("  view-dependent decode + shadow", &t.decode_views),
            ("render", &t.render),
            ("output", &t.output),
            ("frame", &t.total),
        ] {
            s.push_str(&format!(
                "  {name:<32} p50 {:7.2} ms  p95 {:7.2} ms  p99 {:7.2} ms\n",
                quantile(v, 0.5),
                quantile(v, 0.95),
                quantile(v, 0.99)
            ));
        }
        s
    }
}

/// A pose line of the rig with `joints` joints (see the module doc); `line` numbers the error.
pub fn parse_pose_line(text: &str, joints: usize, line: usize) -> Result<Pose, String> {
    let values = text
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f32>().map_err(|e| format!("line {line}: {t:?}: {e}")))
        .collect::<Result<Vec<f32>, String>>()?;
    let want = 3 + 3 * joints;
    if values.len() != want {
        return Err(format!(
            "line {line}: {} numbers, expected 3 + 3 × {joints} = {want} (root displacement in mm, then each joint's axis-angle in rig order)",
            values.len()
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(format!("line {line}: number {} is {}", i + 1, values[i]));
    }
    let v3 = |i: usize| Vec3::new(values[i], values[i + 1], values[i + 2]);
    Ok(Pose { translation: v3(0), rotations: (0..joints).map(|j| v3(3 + 3 * j)).collect() })
}

/// Drives `run`'s avatar from `source` into `sink`; see the module doc.
pub fn drive(
    run: &Path,
    source: PoseSource,
    mut sink: FrameSink<'_>,
    opts: &DriveOptions,
    device: &Device,
) -> Result<DriveReport, TrainError> {
    let timer = Instant::now();
    let (mut driven, mut lines) = match source {
        PoseSource::Bvh(d) => (PoseDrivenAvatar::open(run, &PoseClip { window: opts.window, ..d }, device)?, None),
        PoseSource::Lines(r) => (PoseDrivenAvatar::open_stream(run, opts.window, device)?, Some(r.lines())),
    };
    if let Some(rays) = opts.ao_rays {
        if rays == 0 {
            return Err(TrainError::value("--ao-rays", "must be at least 1"));
        }
        driven.views.ao_rays = rays;
    }
    let clip = driven.len();
    let period = opts.orbit_frames.unwrap_or(if lines.is_some() { 120 } else { clip });
    if let FrameSink::Pngs(dir) = &sink {
        std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    }
    let joints = driven.rig().len();
    let mut times = DriveTimes::default();
    let (mut width, mut height) = (0, 0);
    let (mut t, mut line_no) = (0, 0);
    let ms = |since: Instant| since.elapsed().as_secs_f64() * 1e3;
    loop {
        let start = Instant::now();
        // The next pose: the clip's, or the next pose line.
        if let Some(lines) = lines.as_mut() {
            let pose = loop {
                line_no += 1;
                match lines.next() {
                    None => break None,
                    Some(Err(e)) => return Err(TrainError::value("drive: pose input", format!("line {line_no}: {e}"))),
                    Some(Ok(l)) if l.trim().is_empty() || l.trim_start().starts_with('#') => continue,
                    Some(Ok(l)) => {
                        break Some(
                            parse_pose_line(&l, joints, line_no)
                                .map_err(|m| TrainError::value("drive: pose input", m))?,
                        );
                    }
                }
            };
            match pose {
                Some(p) => driven.push(p),
                None => break,
            }
        } else if t == clip {
            break;
        }
        times.pose.push(ms(start));
        let s = Instant::now();
        let z = driven.clothing_latent(t);
        times.temporal_cnn.push(ms(s));
        let s = Instant::now();
        let cam = orbit(driven.root(t), if period == 0 { 0 } else { t % period }, period.max(1));
        let decoded = driven.decode_latent(t, z, std::slice::from_ref(&cam));
        times.decode.push(ms(s));
        let [g, r, v] = decoded.stage_ms;
        times.decode_geometry.push(g);
        times.view_rays_and_ao.push(r);
        times.decode_views.push(v);
        let s = Instant::now();
        let image = driven.views.render(std::slice::from_ref(&cam), &decoded).image;
        let [_, _, h, w] = image.dims();
        let rgb = all_u8(image);
        times.render.push(ms(s));
        let s = Instant::now();
        (width, height) = (w, h);
        match &mut sink {
            FrameSink::Raw(out) => {
                out.write_all(&rgb).map_err(|e| TrainError::value("drive: frame output", e.to_string()))?
            }
            FrameSink::Pngs(dir) => {
                Image8 { width: w, height: h, channels: 3, data: rgb }.write(&dir.join(format!("frame_{t:05}.png")))?
            }
            FrameSink::Discard => {}
        }
        times.output.push(ms(s));
        times.total.push(ms(start));
        t += 1;
    }
    if let FrameSink::Raw(out) = &mut sink {
        out.flush().map_err(|e| TrainError::value("drive: frame output", e.to_string()))?;
    }
    Ok(DriveReport { frames: t, width, height, window: driven.window, times, seconds: timer.elapsed().as_secs_f64() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_lines_parse_or_name_their_line() {
        let p = parse_pose_line("1, 2 3  0.5 0 0 0 0 -0.25", 2, 1).unwrap();
        assert_eq!(p.translation, Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(p.rotations, vec![Vec3::new(0.5, 0.0, 0.0), Vec3::new(0.0, 0.0, -0.25)]);
        let e = parse_pose_line("1 2 3", 2, 7).unwrap_err();
        assert!(e.contains("line 7: 3 numbers, expected 3 + 3 × 2 = 9"), "{e}");
        let e = parse_pose_line("1 2 x 0 0 0 0 0 0", 2, 3).unwrap_err();
        assert!(e.starts_with("line 3: \"x\""), "{e}");
        let e = parse_pose_line("1 2 3 NaN 0 0 0 0 0", 2, 4).unwrap_err();
        assert!(e.contains("line 4: number 4 is NaN"), "{e}");
    }

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(
            (quantile(&v, 0.5), quantile(&v, 0.95), quantile(&v, 0.99), quantile(&v, 1.0)),
            (50.0, 95.0, 99.0, 100.0)
        );
        assert_eq!(quantile(&[3.0], 0.99), 3.0);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
