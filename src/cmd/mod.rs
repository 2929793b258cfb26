pub mod avatar;
pub mod bench;
pub mod dataset;
pub mod demo;
pub mod fuzz;
pub mod info;
pub mod inverse;
pub mod pose;
pub mod progress;
pub mod register;
pub mod render;
pub mod show;
pub mod synth;
pub mod train;

pub use progress::Progress;

/// A progress display in the project's style (see [`progress`]).
pub fn progress_bar(total: u64, what: &str) -> Progress {
    Progress::new(total, what)
}

/// One progress display per stage of a multi-stage command, replaced when the stage changes.
#[derive(Default)]
pub struct StageBars(std::sync::Mutex<Option<(String, Progress)>>);

impl StageBars {
    pub fn update(&self, stage: &str, done: usize, total: usize) {
        let mut b = self.0.lock().expect("progress lock");
        if b.as_ref().is_none_or(|(s, _)| s != stage) {
            if let Some((_, old)) = b.take() {
                old.finish();
            }
            *b = Some((stage.to_string(), progress_bar(total as u64, stage)));
        }
        let (_, pb) = b.as_ref().expect("set above");
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    }

    pub fn finish(&self) {
        if let Some((_, pb)) = self.0.lock().expect("progress lock").take() {
            pb.finish();
        }
    }
}

use std::path::PathBuf;

/// Body asset overrides shared by the commands (defaults: the committed MakeHuman assets).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct BodyArgs {
    /// MakeHuman-format OBJ (decimetres; converted to mm at load).
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// MakeHuman rig JSON.
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// MakeHuman weights JSON.
    #[arg(long)]
    pub weights: Option<PathBuf>,
}

impl BodyArgs {
    pub fn load(&self) -> anyhow::Result<geometry::body::BodyModel> {
        let d = data::AssetPaths::default();
        let mesh = self.mesh.clone().unwrap_or(d.base_obj);
        let rig = self.rig.clone().unwrap_or(d.rig);
        let weights = self.weights.clone().unwrap_or(d.weights);
        Ok(geometry::body::BodyModel::load(&mesh, &rig, &weights)?)
    }
}
