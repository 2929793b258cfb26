//! export and view: the avatar as a glTF binary (+ per-frame OBJ), and a self-contained HTML page
//! that plays it (three.js, vendored in `viewer/dist`).

use super::progress_bar;
use anyhow::Context;
use base64::Engine;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use train::score::render::LatentSource;

#[derive(clap::Args)]
pub struct ExportArgs {
    /// The trained run, with its temporal CNN of the window.
    #[arg(long)]
    pub run: PathBuf,
    #[command(flatten)]
    pub clip: super::ClipArgs,
    /// What drives the clothing: `tcn` (the temporal CNN from the poses; the only driver a
    /// clip without photos has).
    #[arg(long, default_value = "tcn", value_parser = super::choices::<LatentSource>(&["encoder", "tcn"]))]
    pub driver: LatentSource,
    /// The glTF binary (`.glb`); its folder must exist.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write per frame and layer OBJ + MTL + PNG into this folder (default: none).
    #[arg(long)]
    pub obj: Option<PathBuf>,
    /// Replace --out and write into --obj even when they hold files that are not an earlier
    /// export's.
    #[arg(long)]
    pub force: bool,
}

pub fn export(a: ExportArgs) -> anyhow::Result<()> {
    if a.driver != LatentSource::Tcn {
        anyhow::bail!("--driver {:?}: an exported clip is driven by pose only; use --driver tcn", a.driver);
    }
    let device = super::device()?;
    let drive = a.clip.drive();
    let own_glb = |b: &[u8]| geometry::gltf::Glb::parse(b, &a.out).is_ok();
    data::staging::check_file_replaceable(&a.out, "export", a.force, own_glb)?;
    if let Some(dir) = &a.obj {
        data::staging::claim_folder(&data::staging::OutputPath::new(dir, a.force), "export", &[&a.run])?;
    }
    let bar = progress_bar(0, "export");
    let s = train::drive::export::export(&a.run, &drive, &a.out, a.obj.as_deref(), &device, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    crate::say!(
        "exported {} frames (temporal CNN window {}) in {:.1} s → {} ({:.1} MB, glTF 2.0: body and clothing nodes, morph-target animation){}",
        s.frames,
        s.window,
        s.seconds,
        s.glb.display(),
        s.glb_bytes as f64 / 1e6,
        s.obj_dir.as_ref().map(|d| format!("; per-frame OBJ + MTL + PNG in {}", d.display())).unwrap_or_default()
    );
    crate::say!("view it: twolayer view --glb {}", a.out.display());
    super::report(&s)?;
    Ok(())
}

#[derive(clap::Args)]
pub struct ViewArgs {
    /// The glTF binary of `twolayer export`.
    #[arg(long)]
    pub glb: PathBuf,
    /// The HTML page (default: the GLB's path with `.html`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also serve the page on 127.0.0.1:PORT until interrupted.
    #[arg(long)]
    pub serve: Option<u16>,
    /// Replace --out even when it is not an earlier viewer page.
    #[arg(long)]
    pub force: bool,
}

/// What every viewer page starts its title with (how `view` knows its own earlier page).
const PAGE_TITLE: &str = "<title>twolayer avatar — ";

const PAGE: &str = include_str!("../../viewer/page.html");
const BUNDLE: &str = include_str!("../../viewer/dist/viewer.bundle.js");

/// The viewer page with `glb` embedded: one file, no network.
pub fn page(glb: &[u8], title: &str) -> String {
    let b64 = base64::engine::general_purpose::STANDARD.encode(glb);
    let title: String = title.chars().map(|c| if matches!(c, '<' | '>' | '&' | '"') { '_' } else { c }).collect();
    let mut out = String::with_capacity(PAGE.len() + BUNDLE.len() + b64.len());
    let mut rest = PAGE;
    for (key, value) in [("{{TITLE}}", title.as_str()), ("{{GLB}}", b64.as_str()), ("{{BUNDLE}}", BUNDLE)] {
        let (before, after) = rest.split_once(key).expect("viewer/page.html has its placeholders in order");
        out.push_str(before);
        out.push_str(value);
        rest = after;
    }
    out.push_str(rest);
    out
}

pub fn view(a: ViewArgs) -> anyhow::Result<()> {
    let bytes = std::fs::read(&a.glb).with_context(|| format!("{}: cannot read", a.glb.display()))?;
    geometry::gltf::Glb::parse(&bytes, &a.glb)?;
    let out = a.out.clone().unwrap_or_else(|| a.glb.with_extension("html"));
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !parent.is_dir() {
        anyhow::bail!("{}: the output's folder {} does not exist", out.display(), parent.display());
    }
    let own_page = |b: &[u8]| b.windows(PAGE_TITLE.len()).any(|w| w == PAGE_TITLE.as_bytes());
    data::staging::check_file_replaceable(&out, "view", a.force, own_page)?;
    let title = a.glb.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let html = page(&bytes, &title);
    geometry::io::write_atomic(&out, html.as_bytes())?;
    crate::say!(
        "viewer page → {} (open it in a browser: drag to orbit, the checkbox hides the clothing)",
        out.display()
    );
    super::report(&serde_json::json!({"page": out, "bytes": html.len()}))?;
    if let Some(port) = a.serve {
        serve(html.as_bytes(), port)?;
    }
    Ok(())
}

/// How long one client may take to send its request or to take the page.
const CLIENT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// Serves `page` to every GET on 127.0.0.1:`port` until the process is interrupted; each client
/// on its own thread with read and write timeouts, so one idle client blocks nobody.
fn serve(page: &[u8], port: u16) -> anyhow::Result<()> {
    let listener = std::net::TcpListener::bind(("127.0.0.1", port)).with_context(|| format!("127.0.0.1:{port}"))?;
    crate::say!("serving on http://127.0.0.1:{port}/ (Ctrl-C to stop)");
    let page: std::sync::Arc<[u8]> = page.into();
    for stream in listener.incoming() {
        let Ok(mut stream) = stream else { continue };
        let page = page.clone();
        std::thread::spawn(move || {
            let _ = stream.set_read_timeout(Some(CLIENT_TIMEOUT));
            let _ = stream.set_write_timeout(Some(CLIENT_TIMEOUT));
            let mut request = [0u8; 4096];
            if stream.read(&mut request).is_err() {
                return; // timed out or gone
            }
            let head = format!(
                "HTTP/1.1 200 OK\r\nContent-Type: text/html; charset=utf-8\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                page.len()
            );
            let _ = stream.write_all(head.as_bytes()).and_then(|_| stream.write_all(&page));
        });
    }
    Ok(())
}
