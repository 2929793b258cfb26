//! `twolayer fuzz`: a mutation fuzzer for every file reader, seeded from the real files (the
//! committed assets and configs, and files the project itself writes). Each case mutates a seed
//! (bit flips, interesting bytes, deleted / duplicated / inserted ranges, truncation, numbers
//! replaced by extreme ones), writes it to disk and runs the reader on it. A reader may refuse
//! any input with an error; a panic, a case slower than `--hang-seconds` (a watchdog thread
//! catches one that never returns, saves its input and ends the run), or a process whose
//! peak memory passes `--max-rss-mb` is a finding: the input is saved under `--found` and the
//! command exits non-zero; a process that dies instead (an allocation failure aborts) leaves its
//! last input in `--found/.current/<reader>/`. `--replay DIR` runs every saved input (`DIR/<reader>/*`) once — the
//! regression corpus under `tests/fuzz/`.

use anyhow::{Context, bail};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct FuzzArgs {
    /// Readers to fuzz (default: all): obj, ply, bvh, rig, weights, target, image, safetensors,
    /// synth-config, register-config, train-config, checkpoint-state, and in a real capture or
    /// dataset folder capture-json, cameras-json, keypoints2d, keypoints3d, registration-json,
    /// dataset-manifest.
    pub readers: Vec<String>,
    /// Seconds per reader.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Seed of the mutations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where inputs that found a problem are saved (`<dir>/<reader>/`).
    #[arg(long, default_value = "fuzz-found")]
    pub found: PathBuf,
    /// Run each saved input under DIR/<reader>/ once instead of fuzzing.
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// A case running longer is a hang: a finding (one that never returns stops the run there,
    /// its input saved).
    #[arg(long, default_value_t = 5.0)]
    pub hang_seconds: f64,
    /// Testing: every case of the chosen readers hangs (never returns), to exercise the watchdog.
    #[arg(long, hide = true)]
    pub inject_hang: bool,
    /// Peak memory (MB) beyond which an input counts as a finding.
    #[arg(long, default_value_t = 4096)]
    pub max_rss_mb: u64,
    /// Fuzz shard I of N: a contiguous block of the chosen readers (their findings go to
    /// --found/<reader>/ as without it, so the shards may share one --found). Without it, a
    /// Slurm, Kubernetes or AWS Batch array task takes the shard of its index (docs/scale.md).
    #[arg(long)]
    pub shard: Option<data::shard::Shard>,
}

/// A reader under test: the file name its input gets, and what reads it. A folder reader's
/// input is one file (`file`, relative) of a copy of a real folder (`folder`), and `run` gets
/// the folder.
struct Reader {
    name: &'static str,
    file: String,
    seeds: Vec<Vec<u8>>,
    folder: Option<PathBuf>,
    run: Box<dyn Fn(&Path) -> Result<(), String>>,
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)?.flatten() {
        let dst = to.join(e.file_name());
        if e.path().is_dir() { copy_dir(&e.path(), &dst)? } else { std::fs::copy(e.path(), dst).map(|_| ())? }
    }
    Ok(())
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

fn read(p: &Path) -> anyhow::Result<Vec<u8>> {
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

fn readers(work: &Path) -> anyhow::Result<Vec<Reader>> {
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
    let config = |name: &str| read(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs").join(name));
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

/// xorshift64*: the cases are a function of `--seed`.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const INTERESTING: [&[u8]; 14] = [
    b"0",
    b"-1",
    b"4294967296",
    b"18446744073709551616",
    b"1e400",
    b"-1e400",
    b"nan",
    b"inf",
    b"",
    b"\n",
    b" ",
    b"\"",
    b"{",
    b"\x00",
];

/// One to four mutations of `seed`.
fn mutate(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut v = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let n = v.len();
        let at = rng.below(n + 1);
        match rng.below(8) {
            0 if n > 0 => v[at.min(n - 1)] ^= 1 << rng.below(8),
            1 if n > 0 => v[at.min(n - 1)] = [0u8, 0xff, 0x7f, 0x80, b'-', b'9', b'.', b'e'][rng.below(8)],
            2 => {
                let len = rng.below(64.min(n - at + 1));
                v.drain(at..at + len);
            }
            3 => {
                let len = rng.below(256.min(n - at + 1));
                let chunk = v[at..at + len].to_vec();
                let to = rng.below(v.len() + 1);
                v.splice(to..to, chunk);
            }
            4 => {
                let bytes: Vec<u8> = (0..1 + rng.below(8)).map(|_| rng.next() as u8).collect();
                v.splice(at..at, bytes);
            }
            5 => v.truncate(at),
            _ => {
                // Replace a run of digits by an extreme value.
                let digits: Vec<usize> = (0..n).filter(|&i| v[i].is_ascii_digit()).collect();
                if !digits.is_empty() {
                    let s = digits[rng.below(digits.len())];
                    let e = (s..n).find(|&i| !v[i].is_ascii_digit()).unwrap_or(n);
                    v.splice(s..e, INTERESTING[rng.below(INTERESTING.len())].iter().copied());
                }
            }
        }
    }
    v
}

fn peak_rss_mb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb / 1024)
}

static PANIC_AT: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());

/// `--inject-hang`.
static INJECT_HANG: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// The case being run: when it started, its reader and where its input is.
static RUNNING: std::sync::Mutex<Option<(Instant, &'static str, PathBuf)>> = std::sync::Mutex::new(None);

/// A thread that ends the process when a case runs past `hang` (a reader that never returns
/// cannot be timed after it returns): the input is saved under `found` as a finding, exit 1.
fn watchdog(found: PathBuf, hang: Duration) {
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(Duration::from_millis(50));
            let running = RUNNING.lock().unwrap().clone();
            if let Some((start, reader, input)) = running.filter(|(s, _, _)| s.elapsed() > hang) {
                let saved = std::fs::read(&input).ok().and_then(|b| save(&found, reader, &b).ok());
                crate::say!(
                    "{reader}: hung: still running after {:.1} s (input saved to {})",
                    start.elapsed().as_secs_f64(),
                    saved.map_or("nowhere: unreadable".into(), |p| p.display().to_string())
                );
                std::process::exit(1);
            }
        }
    });
}

/// Runs a reader on one input (`input`: the file that holds it, `path`: what the reader reads);
/// `Some(problem)` for a panic or a slow case (a case past `hang` that never returns ends the
/// process from [`watchdog`]).
fn case(r: &Reader, path: &Path, input: &Path, hang: Duration) -> Option<String> {
    let t = Instant::now();
    *RUNNING.lock().unwrap() = Some((t, r.name, input.to_path_buf()));
    if INJECT_HANG.load(std::sync::atomic::Ordering::Relaxed) {
        loop {
            std::thread::park();
        }
    }
    let outcome = catch_unwind(AssertUnwindSafe(|| (r.run)(path)));
    *RUNNING.lock().unwrap() = None;
    let took = t.elapsed();
    match outcome {
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic".into());
            Some(format!("panicked at {}: {msg}", PANIC_AT.lock().unwrap()))
        }
        Ok(_) if took > hang => Some(format!("took {:.1} s", took.as_secs_f64())),
        Ok(_) => None,
    }
}

fn save(found: &Path, reader: &str, input: &[u8]) -> anyhow::Result<PathBuf> {
    let dir = found.join(reader);
    std::fs::create_dir_all(&dir)?;
    let hash: u64 = input.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ b as u64).wrapping_mul(0x1000_0000_01b3));
    let p = dir.join(format!("{hash:016x}"));
    std::fs::write(&p, input)?;
    Ok(p)
}

pub fn run(a: FuzzArgs) -> anyhow::Result<()> {
    let work = std::env::temp_dir().join(format!("twolayer-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;
    let result = fuzz(&a, &work);
    let _ = std::fs::remove_dir_all(&work);
    result
}

fn fuzz(a: &FuzzArgs, work: &Path) -> anyhow::Result<()> {
    let all = readers(work)?;
    let chosen: Vec<&Reader> = if a.readers.is_empty() {
        all.iter().collect()
    } else {
        a.readers
            .iter()
            .map(|n| {
                all.iter().find(|r| r.name == n).with_context(|| {
                    format!("no reader '{n}': one of {:?}", all.iter().map(|r| r.name).collect::<Vec<_>>())
                })
            })
            .collect::<anyhow::Result<_>>()?
    };
    let chosen = match super::shard::resolve("fuzz", a.shard)? {
        Some(s) if s.count > chosen.len() => {
            anyhow::bail!("fuzz --shard {s}: {} shards for {} readers", s.count, chosen.len())
        }
        Some(s) => chosen[s.block(chosen.len())].to_vec(),
        None => chosen,
    };
    // Panics are findings, reported once per case with where they happened, not printed by the
    // default hook.
    std::panic::set_hook(Box::new(|info| {
        if let Some(l) = info.location() {
            *PANIC_AT.lock().unwrap() = format!("{}:{}", l.file(), l.line());
        }
    }));
    let hang = Duration::from_secs_f64(a.hang_seconds);
    watchdog(a.found.clone(), hang);
    INJECT_HANG.store(a.inject_hang, std::sync::atomic::Ordering::Relaxed);
    let mut findings = 0;
    let mut rows = Vec::new();
    for r in chosen {
        // The case's file lies under `--found`: after a crash that no unwinding catches (an
        // allocation failure aborts), the input that caused it is still there.
        let case_root = a.found.join(".current").join(r.name);
        let path = case_root.join(&r.file);
        if let Some(folder) = &r.folder {
            let _ = std::fs::remove_dir_all(&case_root);
            copy_dir(folder, &case_root)?;
        }
        std::fs::create_dir_all(path.parent().unwrap())?;
        let target = if r.folder.is_some() { case_root.clone() } else { path.clone() };
        if let Some(dir) = &a.replay {
            let inputs: Vec<PathBuf> = std::fs::read_dir(dir.join(r.name))
                .map(|rd| rd.flatten().map(|e| e.path()).collect())
                .unwrap_or_default();
            for input in &inputs {
                std::fs::write(&path, read(input)?)?;
                if let Some(problem) = case(r, &target, &path, hang) {
                    crate::say!("{} {}: {problem}", r.name, input.display());
                    findings += 1;
                }
            }
            let _ = std::fs::remove_dir_all(a.found.join(".current").join(r.name));
            crate::say!("{}: {} saved inputs replayed", r.name, inputs.len());
            rows.push(serde_json::json!({"reader": r.name, "replayed": inputs.len()}));
            continue;
        }
        let mut rng = Rng(a.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
        let start = Instant::now();
        let (mut cases, mut slowest) = (0usize, Duration::ZERO);
        while start.elapsed().as_secs_f64() < a.seconds {
            let seed = &r.seeds[rng.below(r.seeds.len())];
            let input = mutate(seed, &mut rng);
            std::fs::write(&path, &input)?;
            let t = Instant::now();
            let problem = case(r, &target, &path, hang);
            slowest = slowest.max(t.elapsed());
            cases += 1;
            if let Some(problem) = problem {
                let saved = save(&a.found, r.name, &input)?;
                crate::say!("{}: {problem} (input saved to {})", r.name, saved.display());
                findings += 1;
            }
            if peak_rss_mb() > a.max_rss_mb {
                let saved = save(&a.found, r.name, &input)?;
                crate::say!("{}: peak memory {} MB (input saved to {})", r.name, peak_rss_mb(), saved.display());
                findings += 1;
                break;
            }
        }
        let _ = std::fs::remove_dir_all(a.found.join(".current").join(r.name));
        crate::say!(
            "{}: {cases} cases in {:.1} s, slowest {:.3} s, peak RSS {} MB",
            r.name,
            start.elapsed().as_secs_f64(),
            slowest.as_secs_f64(),
            peak_rss_mb()
        );
        rows.push(serde_json::json!({
            "reader": r.name, "cases": cases, "seconds": start.elapsed().as_secs_f64(),
            "slowest_s": slowest.as_secs_f64(), "peak_rss_mb": peak_rss_mb(),
        }));
    }
    let _ = std::fs::remove_dir(a.found.join(".current"));
    if findings > 0 {
        bail!("{findings} inputs panicked, hung or ran out of memory");
    }
    super::report(&rows)?;
    Ok(())
}
