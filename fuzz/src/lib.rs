//! The readers under coverage-guided fuzzing, one function per target (`fuzz_targets/`): each
//! writes the input where the reader expects a file (in a folder of this process) and reads it
//! as the commands do. A reader may refuse any input with an error; a panic, a hang (libFuzzer's
//! `-timeout`) or an allocation past `-rss_limit_mb` is a finding.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// This process's folder for the inputs and the fixtures.
fn work() -> &'static Path {
    static W: OnceLock<PathBuf> = OnceLock::new();
    W.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("twolayer-libfuzzer-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("fuzz work folder");
        d
    })
}

/// `data` as the file `name` of the work folder.
fn input(name: &str, data: &[u8]) -> PathBuf {
    let p = work().join(name);
    std::fs::write(&p, data).expect("write the input");
    p
}

fn asset(rel: &str) -> PathBuf {
    data::assets::assets_dir().join(rel)
}

/// The MakeHuman base mesh and the cmu_mb rig on it (what rig and weights files are read against).
fn body() -> &'static (geometry::obj::ObjMesh, geometry::rig::Rig) {
    static B: OnceLock<(geometry::obj::ObjMesh, geometry::rig::Rig)> = OnceLock::new();
    B.get_or_init(|| {
        let base = geometry::obj::ObjMesh::read(&asset("makehuman/base.obj")).expect("base mesh");
        let rig = geometry::rig::Rig::load(&asset("makehuman/rigs/rig.cmu_mb.json"), &base, 1.0).expect("rig");
        (base, rig)
    })
}

pub fn obj(data: &[u8]) {
    let _ = geometry::obj::ObjMesh::read(&input("m.obj", data));
}

pub fn ply(data: &[u8]) {
    let _ = geometry::ply::read_ply(&input("s.ply", data));
}

pub fn bvh(data: &[u8]) {
    let _ = geometry::bvh::Bvh::read(&input("c.bvh", data));
}

pub fn rig(data: &[u8]) {
    let _ = geometry::rig::Rig::load(&input("rig.json", data), &body().0, 1.0);
}

pub fn weights(data: &[u8]) {
    let (base, rig) = body();
    let _ = geometry::rig::SkinWeights::load(&input("weights.json", data), rig, base.positions.len());
}

/// Shape targets and face units (one format).
pub fn target(data: &[u8]) {
    let _ = geometry::targets::Target::read(&input("t.target", data));
}

/// PNG or JPEG, as the capture loader reads photos and segmentations.
pub fn image(data: &[u8]) {
    let name = if data.starts_with(&[0xFF, 0xD8]) { "i.jpg" } else { "i.png" };
    let _ = data::image::Image8::read(&input(name, data)).map(|im| im.into_rgb());
}

pub fn safetensors(data: &[u8]) {
    let p = input("f.safetensors", data);
    if data::tensors::check_header(&p).is_ok() {
        let _ = data::tensors::read_tensors(&p);
    }
}

static CAPTURE: OnceLock<PathBuf> = OnceLock::new();

/// The fixture of [`capture_json`], made before fuzzing starts (it takes seconds).
pub fn capture_fixture() {
    CAPTURE.get_or_init(|| {
        let mut c = data::synth::config::SynthConfig::default();
        c.motion.frames = "20..21".into();
        c.cameras.per_ring = 1;
        (c.cameras.width, c.cameras.height) = (16, 16);
        (c.render.texture_size, c.render.ao_rays) = (16, 1);
        let root = work().join("capture");
        data::synth::synthesize(&c, &data::AssetPaths::default(), &root, &|_, _| {}).expect("fixture capture");
        root
    });
}

/// A one-frame synthetic capture of 3 cameras at 16² ([`capture_fixture`]), its `capture.json`
/// or `cameras.json` replaced by the input (the first byte picks which), opened and read as the
/// commands do.
pub fn capture_json(data: &[u8]) {
    let root = CAPTURE.get().expect("capture_fixture() runs first");
    let Some((&which, json)) = data.split_first() else { return };
    let file = if which % 2 == 0 { "capture.json" } else { "cameras.json" };
    let keep = std::fs::read(root.join(file)).expect("fixture file");
    std::fs::write(root.join(file), json).expect("write the input");
    if let Ok(c) = data::capture::Capture::open(root) {
        let _ = c.read_image(0, 0);
        let _ = c.read_keypoints2d(0);
    }
    std::fs::write(root.join(file), keep).expect("restore the fixture");
}

/// Every TOML config reader on the same text: synth, register, training (+ model), slide.
pub fn toml_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let p = Path::new("fuzz.toml");
    let _ = data::synth::config::SynthConfig::from_toml(text, p);
    let _ = register::config::RegisterConfig::from_toml(text, p);
    let _ = train::run::config::TrainingConfig::from_toml_str(text, p);
    let _ = data::slide::SlideConfig::from_file(&input("slide.toml", data));
}

pub fn glb(data: &[u8]) {
    if let Ok(g) = geometry::gltf::Glb::parse(data, Path::new("a.glb")) {
        let _ = g.json.get("accessors");
    }
}

/// A checkpoint folder (written once) whose `manifest.json` is the input, verified and its
/// state read as `train --resume` does.
pub fn checkpoint_manifest(data: &[u8]) {
    static CKPT: OnceLock<PathBuf> = OnceLock::new();
    let dir = CKPT.get_or_init(|| {
        let run = work().join("run");
        let state = train::run::checkpoint::TrainState {
            iteration: 7,
            seed: 3,
            epoch_len: 12,
            recent_losses: vec![1.5, 2.5],
            config_hash: "abc".into(),
        };
        train::run::checkpoint::save(&run, &state, "{}", 1, |d| {
            for f in ["model.bpk", "optim.bpk"] {
                std::fs::write(d.join(f), b"records").map_err(|e| e.to_string())?;
            }
            Ok(())
        })
        .expect("fixture checkpoint")
    });
    let manifest = dir.join("manifest.json");
    let keep = std::fs::read(&manifest).expect("fixture manifest");
    std::fs::write(&manifest, data).expect("write the input");
    if train::run::checkpoint::verify(dir).is_ok() {
        let _ = train::run::checkpoint::read_state(dir, "abc");
    }
    std::fs::write(&manifest, keep).expect("restore the fixture");
}
