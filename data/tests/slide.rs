//! The sliding correction (`data::slide`) on a synthetic capture: the ground-truth garment slid
//! along its own surface by a known amount that changes from frame to frame is brought back,
//! scored against the ground truth (`gt/`); and the command-level sequence writer.

use data::capture::Capture;
use data::drift::DriftReference;
use data::registered::RegisteredSequence;
use data::slide::{SlideConfig, SlideFrame, SlideLayout, correct_sliding, slide_sequence};
use data::synth::config::SynthConfig;
use data::synth::synthesize;
use geometry::Vec2;
use geometry::mesh::TriMesh;

#[test]
fn a_known_frame_to_frame_slide_of_the_true_garment_is_corrected() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = SynthConfig::default();
    c.motion.frames = "1..5".into();
    c.cameras.per_ring = 4;
    c.render.texture_size = 256;
    c.render.ao_rays = 8;
    let capture = dir.path().join("capture");
    synthesize(&c, &data::AssetPaths::default(), &capture, &|_, _| {}).unwrap();
    let cap = Capture::open(&capture).unwrap();
    let gt = RegisteredSequence::open(&capture.join("gt")).unwrap();
    let cfg = SlideConfig::default();
    let g = &gt.garment;
    let layout = SlideLayout::new(&g.mesh.faces, g.mesh.num_vertices(), &g.uv, cfg.texture_size).unwrap();
    // Frame k's garment slid by ±(0.75, −0.5) texels of the 256² layout, the sign
    // alternating: every vertex sees another point of the print in every other frame.
    let shift = Vec2::new(0.75, -0.5);
    let mut frames: Vec<SlideFrame> = (0..gt.num_frames())
        .map(|f| {
            let x = gt.garment_vertices(f).unwrap();
            let sign = if f % 2 == 0 { 1.0 } else { -1.0 };
            let d = vec![shift * sign; layout.num_corners()];
            SlideFrame {
                capture_frame: gt.capture_frames[f],
                meshes: vec![
                    TriMesh::new(gt.body_vertices(f).unwrap(), gt.body.mesh.faces.clone()),
                    TriMesh::new(layout.slide(&x, &g.mesh.faces, &d), g.mesh.faces.clone()),
                ],
            }
        })
        .collect();
    let reference = DriftReference::open(&capture).unwrap().unwrap();
    let score = |frames: &[SlideFrame]| {
        let x: Vec<_> = frames.iter().map(|f| (f.capture_frame, f.meshes[1].positions.clone())).collect();
        reference.score(&gt.garment_to_body, &x).unwrap()
    };
    let before = score(&frames);
    // Scored over the vertices some camera sees: all of them seen is the plain score; the
    // visibility must cover every frame.
    let x: Vec<_> = frames.iter().map(|f| (f.capture_frame, f.meshes[1].positions.clone())).collect();
    let all = vec![vec![true; g.mesh.num_vertices()]; x.len()];
    let seen = reference.score_seen(&gt.garment_to_body, &x, Some(&all)).unwrap().seen.unwrap();
    assert_eq!((seen.fraction, seen.temporal_sliding_mm), (1.0, before.temporal_sliding_mm));
    assert!(
        reference.score_seen(&gt.garment_to_body, &x, Some(&all[1..])).unwrap_err().to_string().contains("3 frames")
    );
    let visible = data::drift::seen_clothing(&cap, &gt).unwrap();
    let share = visible.iter().flatten().filter(|&&s| s).count() as f64 / (4 * g.mesh.num_vertices()) as f64;
    assert!(share > 0.8 && share < 1.0, "{share} of the garment's vertices seen");
    let (report, texture) = correct_sliding(&cap, &mut frames, 1, &g.uv, None, &cfg).unwrap();
    let after = score(&frames);
    eprintln!("before {before:?}\nafter {after:?}\n{report:?}");
    let (b, a) = (before.temporal_sliding_mm.mean, after.temporal_sliding_mm.mean);
    assert!(b > 4.0, "the slide is {b} mm");
    assert!(a < 0.4 * b, "sliding {b} → {a} mm");
    let (b, a) = (before.temporal_correspondence_error_mm.mean, after.temporal_correspondence_error_mm.mean);
    assert!(a < 0.4 * b, "frame-to-frame correspondence {b} → {a} mm");
    // The printed pattern's flow falls with it. (The closest-point texture drift is not asserted:
    // its p95 grows, a few vertices whose closest point lands across a UV seam of the ground
    // truth scoring tens of texels — what the flow measure leaves out.)
    let (b, a) = (before.temporal_texture_flow_texels.mean, after.temporal_texture_flow_texels.mean);
    assert!(a < 0.4 * b, "frame-to-frame texture flow {b} → {a} texels");
    // Along the surface: the distance to it stays below a millimetre (the slide's own chords).
    assert!(after.surface_error_mm.mean < 1.0, "{after:?}");
    assert_eq!(report.rounds.len(), cfg.rounds);
    assert!(report.residual.last() < report.residual.first(), "{report:?}");
    assert_eq!(texture.unwrap().size, cfg.texture_size);

    // The sequence writer: a registered sequence with the same topology, and its report.
    let out = dir.path().join("slid");
    let quick = SlideConfig { rounds: 1, ..cfg };
    let s = slide_sequence(&capture.join("gt"), &capture, &out, &quick).unwrap();
    let slid = RegisteredSequence::open(&out).unwrap();
    assert_eq!(slid.num_frames(), gt.num_frames());
    assert_eq!(slid.garment.mesh.faces, g.mesh.faces);
    assert!(out.join("slide.json").is_file() && out.join("reference.png").is_file());
    // The ground truth needs no correction: it stays within a fraction of a millimetre.
    let (b, a) = (s.before.unwrap(), s.after.unwrap());
    assert!(b.temporal_sliding_mm.mean < 1e-3 && a.temporal_sliding_mm.mean < 1.0, "{a:?}");
    // A bad setting names the file and the key.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "rounds = 2\nsmoothnes = 1.0\n").unwrap();
    let e = SlideConfig::from_file(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.toml") && e.contains("smoothnes"), "{e}");
}
