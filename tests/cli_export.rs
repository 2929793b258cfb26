//! `twolayer export` and `twolayer view` on a tiny trained run: the GLB's frames against the
//! OBJs `twolayer animate` writes for the same clip, the Khronos glTF validator (when
//! `viewer/node_modules` has it), and the viewer page in headless Chromium (when installed) —
//! the avatar drawn, the clothing's colour gone after the toggle. With
//! `TWOLAYER_REQUIRE_VIEWER_TOOLS=1` (as `.ci/run` sets) a missing tool fails the test.

use data::image::Image8;
use geometry::Vec3;
use geometry::gltf::Glb;
use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

mod common;
use common::{SMALL_MAPS, bin, ok, s, small_capture};

fn tool_missing(what: &str) {
    let required = std::env::var("TWOLAYER_REQUIRE_VIEWER_TOOLS").is_ok_and(|v| v == "1");
    assert!(!required, "{what} is not installed, and TWOLAYER_REQUIRE_VIEWER_TOOLS=1");
    eprintln!("skipped: {what} is not installed");
}

fn obj_vertices(path: &Path) -> Vec<Vec3> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let v: Vec<f32> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            Vec3::new(v[0], v[1], v[2])
        })
        .collect()
}

/// Every point of `a` has a point of `b` within `tol` (a 1-unit grid lookup).
fn all_near(a: &[Vec3], b: &[Vec3], tol: f32) -> bool {
    let cell = |p: Vec3| (p.x.floor() as i64, p.y.floor() as i64, p.z.floor() as i64);
    let mut grid: HashMap<(i64, i64, i64), Vec<Vec3>> = HashMap::new();
    for &p in b {
        grid.entry(cell(p)).or_default().push(p);
    }
    a.iter().all(|&p| {
        let (x, y, z) = cell(p);
        (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dz| {
                    grid.get(&(x + dx, y + dy, z + dz)).is_some_and(|v| v.iter().any(|q| q.distance(p) <= tol))
                })
            })
        })
    })
}

/// A mesh's positions at frame `t` (mm): base + target t − 1.
fn glb_frame(glb: &Glb, mesh: usize, t: usize) -> Vec<Vec3> {
    let prim = &glb.json["meshes"][mesh]["primitives"][0];
    let id = |v: &serde_json::Value| v.as_u64().unwrap() as usize;
    let mut p = glb.floats(id(&prim["attributes"]["POSITION"]));
    if t > 0 {
        for (x, d) in p.iter_mut().zip(glb.floats(id(&prim["targets"][t - 1]["POSITION"]))) {
            *x += d;
        }
    }
    p.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2]) * 1000.0).collect()
}

fn glb_texture(glb: &Glb, image: usize, dir: &Path) -> Image8 {
    let view = &glb.json["bufferViews"][glb.json["images"][image]["bufferView"].as_u64().unwrap() as usize];
    let (at, len) = (view["byteOffset"].as_u64().unwrap() as usize, view["byteLength"].as_u64().unwrap() as usize);
    let path = dir.join(format!("texture{image}.png"));
    std::fs::write(&path, &glb.bin[at..at + len]).unwrap();
    Image8::read(&path).unwrap()
}

fn dist(p: &[u8], c: [f32; 3]) -> f32 {
    (0..3).map(|k| (p[k] as f32 - c[k]).powi(2)).sum::<f32>().sqrt()
}

#[test]
#[ignore = "slow tier (30 s or more): cargo test --workspace -- --ignored"]
fn the_export_validates_matches_the_animation_and_plays_in_the_viewer() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("synth.toml"), small_capture()).unwrap();
    ok(bin().args(["synth", "--config", &s(&d.join("synth.toml")), "--out", &s(&d.join("cap"))]));
    ok(bin()
        .args(["dataset", "--capture", &s(&d.join("cap")), "--from-gt", "--out", &s(&d.join("ds"))])
        .args(SMALL_MAPS));
    let run = s(&d.join("run"));
    ok(bin().args(["train", "--config", "configs/tiny.toml", "--data", &s(&d.join("ds")), "--run", &run]));
    let glb_path = d.join("avatar.glb");
    // No temporal CNN yet: the error says how to make one.
    let o = bin().args(["export", "--run", &run, "--out", &s(&glb_path)]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no temporal CNN of window 3") && err.contains("train-tcn"), "{err}");
    ok(bin().args(["train-tcn", "--run", &run]));
    let frames = "100..104";
    ok(bin().args(["animate", "--run", &run, "--frames", frames, "--out", &s(&d.join("anim"))]));
    ok(bin().args(["export", "--run", &run, "--frames", frames, "--out", &s(&glb_path), "--obj", &s(&d.join("obj"))]));

    let glb = Glb::read(&glb_path).unwrap();
    let names: Vec<&str> = (0..2).map(|i| glb.json["nodes"][i]["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["body", "clothing"]);
    assert_eq!(glb.json["animations"][0]["channels"].as_array().unwrap().len(), 2);
    for (mesh, layer) in ["body", "clothing"].iter().enumerate() {
        for t in 0..4 {
            // The GLB's frame (metres back to mm) and the exported OBJ frame are the animated one.
            let animated = obj_vertices(&d.join(format!("anim/{layer}_{t:05}.obj")));
            let exported = obj_vertices(&d.join(format!("obj/{layer}_{t:05}.obj")));
            assert_eq!(animated.len(), exported.len());
            assert!(animated.iter().zip(&exported).all(|(a, b)| a.distance(*b) < 1e-3), "{layer} frame {t}: OBJ");
            let from_glb = glb_frame(&glb, mesh, t);
            assert!(
                all_near(&from_glb, &animated, 0.01) && all_near(&animated, &from_glb, 0.01),
                "{layer} frame {t}: GLB"
            );
        }
        let mtl = std::fs::read_to_string(d.join(format!("obj/{layer}_00003.mtl"))).unwrap();
        assert!(mtl.contains(&format!("map_Kd {layer}_00003.png")), "{mtl}");
        assert_eq!(Image8::read(&d.join(format!("obj/{layer}_00003.png"))).unwrap().width, 16);
    }
    // Bad input: one line naming the problem.
    for (args, want) in
        [(vec!["--driver", "encoder"], "use --driver tcn"), (vec!["--window", "5"], "no temporal CNN of window 5")]
    {
        let o = bin().args(["export", "--run", &run, "--out", &s(&d.join("x.glb"))]).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want) && !err.contains("panicked"), "{args:?}: {err}");
    }
    let missing = d.join("no/such/dir/x.glb");
    let o = bin().args(["export", "--run", &run, "--out", &s(&missing)]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains(&s(&missing)) && err.contains("does not exist"), "{err}");
    std::fs::write(d.join("bad.glb"), b"not a glb at all").unwrap();
    let o = bin().args(["view", "--glb", &s(&d.join("bad.glb"))]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("bad.glb") && err.contains("not a glTF binary"), "{err}");

    // The Khronos validator: no errors (and none of its warnings either).
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if root.join("viewer/node_modules/gltf-validator").is_dir() {
        let o = Command::new("node").arg(root.join("viewer/validate.mjs")).arg(&glb_path).output().unwrap();
        let report = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success() && report.contains("0 errors, 0 warnings"), "{report}");
    } else {
        tool_missing("the glTF validator (npm ci in viewer/)");
    }

    // The viewer page: the GLB embedded, drawn by three.js in headless Chromium.
    let html = d.join("avatar.html");
    ok(bin().args(["view", "--glb", &s(&glb_path), "--out", &s(&html)]));
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("id=\"avatar-glb\"") && !page.contains("{{"), "placeholders left in the page");
    if Command::new("chromium").arg("--version").output().is_err() {
        return tool_missing("chromium");
    }
    let shot = |hash: &str, name: &str| {
        let out = d.join(name);
        let o = Command::new(root.join("viewer/screenshot.sh")).arg(&html).arg(&out).arg(hash).output().unwrap();
        assert!(o.status.success(), "screenshot: {}", String::from_utf8_lossy(&o.stderr));
        if let Ok(keep) = std::env::var("TWOLAYER_SCREENSHOT_DIR") {
            std::fs::copy(&out, Path::new(&keep).join(name)).unwrap();
        }
        Image8::read(&out).unwrap().into_rgb()
    };
    let with = shot("time=0", "viewer.png");
    let without = shot("time=0&clothing=0", "viewer_no_clothing.png");
    assert_eq!((with.width, with.height), (480, 640));
    // "The clothing's colour": colours of the clothing's texture that no body texel is near.
    let texels =
        |im: Image8| im.data.chunks(im.channels).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect::<Vec<_>>();
    let (clothing, body) = (texels(glb_texture(&glb, 1, d)), texels(glb_texture(&glb, 0, d)));
    let background = [30.0, 34.0, 38.0];
    // Below the controls' panel (the top 60 rows).
    let count = |im: &Image8, f: &dyn Fn(&[u8]) -> bool| {
        im.data.chunks(3).enumerate().filter(|(i, p)| i / im.width >= 60 && f(p)).count()
    };
    let subject = |p: &[u8]| dist(p, background) > 25.0;
    let near = |p: &[u8], palette: &[[f32; 3]], r: f32| palette.iter().any(|&c| dist(p, c) < r);
    let clothing_like = |p: &[u8]| subject(p) && near(p, &clothing, 12.0) && !near(p, &body, 30.0);
    let (drawn, dressed) = (count(&with, &subject), count(&with, &clothing_like));
    let area = with.width * (with.height - 60);
    assert!(drawn > area / 50 && drawn < area / 2, "{drawn} subject pixels of {area}");
    assert!(dressed > drawn / 20, "{dressed} clothing-coloured pixels of {drawn}");
    let undressed = count(&without, &clothing_like);
    eprintln!("viewer: {drawn} subject pixels, clothing-coloured {dressed} → {undressed}");
    assert!(undressed * 4 < dressed, "clothing-coloured pixels {dressed} → {undressed} after the toggle");
    assert!(count(&without, &subject) > drawn / 2, "the body is still drawn");
}
