//! What the command-line tests share: the binary, run from the repository root.
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

/// A small synthetic capture's `twolayer synth --config` file: 16 frames, 3 cameras at 64².
pub fn small_capture() -> String {
    testkit::CapturePreset::Tiny.toml("20..36")
}

/// `twolayer dataset`'s map sizes for the small captures: 16² geometry, texture and AO.
pub const SMALL_MAPS: [&str; 6] = ["--geometry-size", "16", "--texture-size", "16", "--ao-size", "16"];

pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_twolayer"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// Runs `c` and fails the test with its stderr unless it succeeds.
pub fn ok(c: &mut Command) {
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

pub fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}
