//! The table of readers: each with the file name its input gets, real seed files (the committed
//! assets and configs, and files the project itself writes) and what reads it, as the commands
//! do. [`NAMES`] lists them in the table's order (`twolayer fuzz`'s choices).

use anyhow::Context;
use std::path::{Path, PathBuf};

/// The readers of [`readers`], in its order: the byte-level readers, then those that read a file
/// inside a real capture or dataset folder.
pub const NAMES: [&str; 19] = [
    "obj",
    "ply",
    "bvh",
    "rig",
    "weights",
    "target",
    "glb",
    "image",
    "safetensors",
    "synth-config",
    "register-config",
    "train-config",
    "checkpoint-state",
    "capture-json",
    "cameras-json",
    "keypoints2d",
    "keypoints3d",
    "registration-json",
    "dataset-manifest",
];

/// A reader under test: the file name its input gets, and what reads it. A folder reader's
/// input is one file (`file`, relative) of a copy of a real folder (`folder`), and `run` gets
/// the folder.
pub struct Reader {
    pub name: &'static str,
    pub file: String,
    pub seeds: Vec<Vec<u8>>,
    pub folder: Option<PathBuf>,
    pub run: Box<dyn Fn(&Path) -> Result<(), String>>,
}

/// A GLB as `twolayer export` writes them: a textured two-frame quad.
fn glb_seed() -> anyhow::Result<Vec<u8>> {
    use geometry::{Vec2, Vec3};
    let faces = vec![[0, 1, 2], [0, 2, 3]];
    let uv = geometry::uv::UvLayout {
        uvs: vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)],
        face_uvs: faces.clone(),
    };
    let quad = vec![Vec3::ZERO, Vec3::X * 100.0, Vec3::new(100.0, 100.0, 0.0), Vec3::Y * 100.0];
    let frames = vec![quad.clone(), quad.iter().map(|p| *p + Vec3::Z * 10.0).collect()];
    let png = data::image::Image8::new(4, 4, 3).encode();
    let layer = geometry::gltf::GltfLayer {
        name: "body",
        faces: &faces,
        uv: &uv,
        frames: &frames,
        texture_png: &png,
        double_sided: false,
    };
    Ok(geometry::gltf::glb_bytes(&[layer], 30.0)?)
}

/// A one-frame synthetic capture (two cameras at 32²) and its dataset, the folder readers' seeds.
fn seed_folders(work: &Path) -> anyhow::Result<(PathBuf, PathBuf)> {
    let mut cfg = data::synth::config::SynthConfig::default();
    cfg.motion.frames = "20..21".into();
    cfg.cameras.per_ring = 1;
    (cfg.cameras.width, cfg.cameras.height) = (32, 32);
    cfg.render.texture_size = 64;
    cfg.render.ao_rays = 4;
    let capture = work.join("capture");
    data::synth::synthesize(&cfg, &data::AssetPaths::default(), &capture, &|_, _| {})?;
    let cap = data::capture::Capture::open(&capture)?;
    let gt = data::registered::RegisteredSequence::open(&capture.join("gt"))?;
    let opts = data::dataset::DatasetOptions {
        geometry_size: 8,
        texture_size: 8,
        ao_size: 8,
        ao_rays: 4,
        validation_fraction: 0.0,
        ..Default::default()
    };
    let dataset = work.join("dataset");
    data::dataset::build_dataset(&cap, &gt, "ground truth", &opts, &dataset, &|_, _| {})?;
    Ok((capture, dataset))
}

/// Everything a capture folder is read for, as the commands read it.
fn read_capture(root: &Path) -> Result<(), String> {
    let c = data::capture::Capture::open(root).map_err(err)?;
    c.read_keypoints2d(0).map_err(err)?;
    c.read_keypoints3d(0).map_err(err)?;
    c.read_scan(0).map_err(err)?;
    c.read_image(0, 0).map_err(err)?;
    c.read_segmentation(0, 0).map(|_| ()).map_err(err)
}

fn asset(rel: &str) -> PathBuf {
    data::assets::assets_dir().join(rel)
}

pub(crate) fn read(p: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(p).with_context(|| format!("seed {}", p.display()))
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// A small OBJ with groups, UVs and normals, and the first lines of the MakeHuman base mesh.
fn obj_seeds() -> anyhow::Result<Vec<Vec<u8>>> {
    let small = b"# cube\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n\
g body\nf 1/1/1 2/2/1 3/3/1\nf 1/1 3/3 4/2\ng joint-a\nf 1 5 6\nf 2//1 5//1 6//1\n"
        .to_vec();
    let base = read(&asset("makehuman/base.obj"))?;
    let cut = base.iter().enumerate().filter(|(_, b)| **b == b'\n').nth(3000).map_or(base.len(), |(i, _)| i + 1);
    Ok(vec![small, base[..cut].to_vec()])
}

/// The CMU clip's hierarchy and its first frames.
fn bvh_seed() -> anyhow::Result<Vec<u8>> {
    let text = String::from_utf8(read(&asset("cmu/01_01.bvh"))?)?;
    let motion = text.find("MOTION").context("the bundled BVH has no MOTION")?;
    let frames: Vec<&str> = text[motion..].lines().skip(3).take(12).collect();
    Ok(format!("{}MOTION\nFrames: {}\nFrame Time: 0.0083333\n{}\n", &text[..motion], frames.len(), frames.join("\n"))
        .into_bytes())
}

/// Every reader, in the order of [`NAMES`], its seeds made under `work` (a one-frame synthetic
/// capture and its dataset among them: seconds).
pub fn readers(work: &Path) -> anyhow::Result<Vec<Reader>> {
    let base = geometry::obj::ObjMesh::read(&asset("makehuman/base.obj"))?;
    let rig_path = asset("makehuman/rigs/rig.cmu_mb.json");
    let rig = geometry::rig::Rig::load(&rig_path, &base, 1.0)?;
    let nv = base.positions.len();
    // Files the project writes: a PLY scan, a safetensors frame, a checkpoint state.
    let ply = work.join("seed.ply");
    let tri = [geometry::Vec3::ZERO, geometry::Vec3::X, geometry::Vec3::Y];
    geometry::ply::write_ply(&ply, &tri, Some(&[geometry::Vec3::Z; 3]), &[[0, 1, 2]])?;
    let st = work.join("seed.safetensors");
    let mut m = data::tensors::TensorMap::new();
    m.insert("a".into(), data::tensors::HostTensor::f32(&[2, 3], &[1.0; 6]));
    m.insert("b".into(), data::tensors::HostTensor::u8(&[4], vec![7; 4]));
    data::tensors::write_tensors(&st, &m)?;
    let state = train::run::checkpoint::TrainState {
        iteration: 7,
        seed: 3,
        epoch_len: 12,
        recent_losses: vec![1.5, 2.5],
        config_hash: "abc".into(),
    };
    let state_json = serde_json::to_vec_pretty(&state)?;
    let faceunit = std::fs::read_dir(asset("faceunits"))?
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "target"))
        .context("no face-unit target among the assets")?;
    let config = |name: &str| read(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs").join(name));
    let train_configs = vec![config("tiny.toml")?, config("small.toml")?];
    let (capture, dataset) = seed_folders(work)?;
    let in_capture = |name: &'static str, file: String| -> anyhow::Result<Reader> {
        Ok(Reader {
            name,
            seeds: vec![read(&capture.join(&file))?],
            file,
            folder: Some(capture.clone()),
            run: Box::new(read_capture),
        })
    };
    let frame = format!("{}.json", data::capture::frame_name(0));
    let mut folder_readers = vec![
        in_capture("capture-json", "capture.json".into())?,
        in_capture("cameras-json", "cameras.json".into())?,
        in_capture("keypoints2d", format!("keypoints2d/{frame}"))?,
        in_capture("keypoints3d", format!("keypoints3d/{frame}"))?,
    ];
    folder_readers.push(Reader {
        name: "registration-json",
        file: "gt/registration.json".into(),
        seeds: vec![read(&capture.join("gt/registration.json"))?],
        folder: Some(capture.clone()),
        run: Box::new(|root| {
            let seq = data::registered::RegisteredSequence::open(&root.join("gt")).map_err(err)?;
            (0..seq.num_frames()).try_for_each(|f| seq.garment_vertices(f).map(|_| ()).map_err(err))
        }),
    });
    folder_readers.push(Reader {
        name: "dataset-manifest",
        file: "manifest.json".into(),
        seeds: vec![read(&dataset.join("manifest.json"))?],
        folder: Some(dataset.clone()),
        run: Box::new(|root| {
            let ds = data::dataset::UvDataset::open(root).map_err(err)?;
            ds.manifest.frames.iter().try_for_each(|&f| ds.read_frame(f).map(|_| ()).map_err(err))
        }),
    });
    let mut readers = vec![
        Reader {
            name: "obj",
            file: "m.obj".into(),
            seeds: obj_seeds()?,
            folder: None,
            run: Box::new(|p| geometry::obj::ObjMesh::read(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "ply",
            file: "s.ply".into(),
            seeds: vec![read(&ply)?],
            folder: None,
            run: Box::new(|p| geometry::ply::read_ply(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "bvh",
            file: "c.bvh".into(),
            seeds: vec![bvh_seed()?],
            folder: None,
            run: Box::new(|p| geometry::bvh::Bvh::read(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "rig",
            file: "rig.json".into(),
            seeds: vec![read(&rig_path)?],
            folder: None,
            run: Box::new(move |p| geometry::rig::Rig::load(p, &base, 1.0).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "weights",
            file: "weights.json".into(),
            seeds: vec![read(&asset("makehuman/rigs/weights.cmu_mb.json"))?],
            folder: None,
            run: Box::new(move |p| geometry::rig::SkinWeights::load(p, &rig, nv).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "target",
            file: "t.target".into(),
            seeds: vec![read(&faceunit)?],
            folder: None,
            run: Box::new(|p| geometry::targets::Target::read(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "glb",
            file: "a.glb".into(),
            seeds: vec![glb_seed()?],
            folder: None,
            run: Box::new(|p| geometry::gltf::Glb::read(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "image",
            file: "i.png".into(),
            seeds: vec![read(&asset("segmentation/body_parts_segmentation.png"))?],
            folder: None,
            run: Box::new(|p| data::image::Image8::read(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "safetensors",
            file: "f.safetensors".into(),
            seeds: vec![read(&st)?],
            folder: None,
            run: Box::new(|p| {
                data::tensors::check_header(p).map_err(err)?;
                data::tensors::read_tensors(p).map(|_| ()).map_err(err)
            }),
        },
        Reader {
            name: "synth-config",
            file: "synth.toml".into(),
            seeds: vec![config("synth.toml")?],
            folder: None,
            run: Box::new(|p| data::synth::config::SynthConfig::load(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "register-config",
            file: "register.toml".into(),
            seeds: vec![config("register.toml")?],
            folder: None,
            run: Box::new(|p| register::config::RegisterConfig::load(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "train-config",
            file: "train.toml".into(),
            seeds: train_configs,
            folder: None,
            run: Box::new(|p| train::run::config::TrainingConfig::load(p).map(|_| ()).map_err(err)),
        },
        Reader {
            name: "checkpoint-state",
            file: "state.json".into(),
            seeds: vec![state_json],
            folder: None,
            run: Box::new(|p| train::run::checkpoint::read_state(p.parent().unwrap(), "abc").map(|_| ()).map_err(err)),
        },
    ];
    readers.extend(folder_readers);
    Ok(readers)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table builds (every seed made or read) and its names are [`NAMES`], in order: the
    /// command line's choices and the help cannot drift from what is fuzzed.
    #[test]
    fn the_table_is_names_in_order() {
        let work = tempfile::tempdir().unwrap();
        let table = readers(work.path()).unwrap();
        assert_eq!(table.iter().map(|r| r.name).collect::<Vec<_>>(), NAMES);
        for r in &table {
            assert!(!r.seeds.is_empty() && r.seeds.iter().all(|s| !s.is_empty()), "{}: no seed", r.name);
        }
    }
}
