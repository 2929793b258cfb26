//! The temporal-window ablation (seed §3): temporal CNNs of every window length trained with
//! several seeds on one run (`twolayer ablate-window`), their held-out scores tabled (mean ±
//! standard deviation over the seeds) and plotted; shards of the (window, seed) pairs merged.

use crate::fit::tcn::{TcnOptions, TcnSummary, train_tcn};
use crate::run::error::TrainError;
use burn::tensor::Device;
use data::shard::Shard;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Mean and sample standard deviation (0 for one value).
fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (mean, var.sqrt())
}

/// What `ablate-window` trains and where its tables go.
#[derive(Clone, Debug)]
pub struct AblationOptions {
    /// Window lengths L.
    pub windows: Vec<usize>,
    /// Seeds per window.
    pub seeds: usize,
    /// Iterations per temporal CNN (default: `train.tcn.iterations`).
    pub iterations: Option<usize>,
    /// Train only this shard's contiguous block of the (window, seed) pairs (windows outer).
    pub shard: Option<Shard>,
}

/// `ablate-window`'s record of what it trained (`ablation.json`), from which its tables are made.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Ablation {
    /// Window lengths L trained.
    pub windows: Vec<usize>,
    /// Seeds per window.
    pub seeds: usize,
    /// The shard trained (none: every pair).
    pub shard: Option<Shard>,
    /// One summary per (window, seed) trained, windows outer.
    pub rows: Vec<TcnSummary>,
}

/// `twolayer ablate-window`: every window trained with `seeds` seeds (the same iteration budget
/// each; the temporal CNNs into `RUN/tcn/`), or with a shard only its block of the pairs. Writes
/// `OUT/ablation.json` ([`Ablation`]) and, when every pair is there (no shard), the tables
/// ([`write_tables`]). Returns it.
pub fn ablate(
    run: &Path,
    out: &Path,
    opts: &AblationOptions,
    device: &Device,
    progress: &dyn Fn(usize, u64),
) -> Result<Ablation, TrainError> {
    if opts.seeds == 0 {
        return Err(TrainError::value("--seeds", "must be at least 1"));
    }
    let pairs: Vec<(usize, u64)> =
        opts.windows.iter().flat_map(|&l| (0..opts.seeds as u64).map(move |seed| (l, seed))).collect();
    let mine = match opts.shard {
        Some(s) if s.count > pairs.len() => {
            return Err(TrainError::value(
                "--shard",
                format!("{s}: {} shards for {} (window, seed) pairs", s.count, pairs.len()),
            ));
        }
        Some(s) => s.block(pairs.len()),
        None => 0..pairs.len(),
    };
    let mut rows = Vec::new();
    for &(l, seed) in &pairs[mine] {
        rows.push(train_tcn(run, l, &TcnOptions { iterations: opts.iterations, loss: None, seed }, device)?);
        progress(l, seed);
    }
    let ablation = Ablation { windows: opts.windows.clone(), seeds: opts.seeds, shard: opts.shard, rows };
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    crate::run::folder::write_json(&out.join("ablation.json"), &ablation)?;
    if opts.shard.is_none() {
        write_tables(&ablation, out)?;
    }
    Ok(ablation)
}

/// Joins the output folders of `ablate-window --shard` (every shard of one task once,
/// `data::shard::check_shards`) into `out`: `ablation.json` and the tables the unsplit command
/// writes.
pub fn merge_ablation(parts: &[PathBuf], out: impl Into<data::staging::OutputPath>) -> Result<Ablation, TrainError> {
    let shards = crate::run::shards::read_shards(parts, "ablation.json", |a: &Ablation| a.shard)?;
    let (_, first) = &shards[0];
    let rows: Vec<TcnSummary> = shards.iter().flat_map(|(_, a)| a.rows.clone()).collect();
    let expected = first.windows.len() * first.seeds;
    if rows.len() != expected {
        return Err(TrainError::invalid(
            &parts[0],
            format!("the shards hold {} of the task's {expected} (window, seed) pairs", rows.len()),
        ));
    }
    let ablation = Ablation { shard: None, rows, ..first.clone() };
    crate::run::shards::write_merged(parts, &out.into(), |dir| {
        crate::run::folder::write_json(&dir.join("ablation.json"), &ablation)?;
        write_tables(&ablation, dir)
    })?;
    Ok(ablation)
}

/// `DIR/ablation.{md,csv}` (mean ± standard deviation over the seeds) and `DIR/ablation.png`
/// (bars with ±1 standard deviation) of every (window, seed) pair.
pub fn write_tables(a: &Ablation, dir: &Path) -> Result<(), TrainError> {
    let (windows, seeds, out) = (&a.windows, a.seeds, &a.rows);
    let mut md = format!(
        "# Temporal window ablation (seed §3)\n\nHeld-out frames, clothing driven by pose; mean ± standard deviation over {seeds} seed(s), the same iteration budget each. Jitter: mean second difference of the clothing vertices over consecutive frames, posed and unposed (the clothing's motion relative to the body), next to the same of the targets (the dataset's clothing: the registration, or the capture's truth for a `--from-gt` dataset).\n\n| L | clothing error mean (mm) | p95 (mm) | unposed jitter (mm) | targets' (mm) | posed jitter (mm) | targets' (mm) | final loss |\n|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "window,seed,error_mean_mm,error_p95_mm,jitter_mm,gt_jitter_mm,unposed_jitter_mm,gt_unposed_jitter_mm,final_loss\n",
    );
    let mut rows: Vec<[(f64, f64); 4]> = Vec::new();
    for &l in windows {
        let runs: Vec<&TcnSummary> = out.iter().filter(|s| s.window == l).collect();
        let col = |f: &dyn Fn(&TcnSummary) -> f64| mean_std(&runs.iter().map(|s| f(s)).collect::<Vec<_>>());
        let (err, p95, unposed, posed) = (
            col(&|s| s.clothing_error_mm.mean),
            col(&|s| s.clothing_error_mm.p95),
            col(&|s| s.unposed_jitter_mm),
            col(&|s| s.jitter_mm),
        );
        let (gt_unposed, gt_posed) = (runs[0].ground_truth_unposed_jitter_mm, runs[0].ground_truth_jitter_mm);
        let loss = col(&|s| s.final_loss);
        md.push_str(&format!(
            "| {l} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.3} ± {:.3} | {gt_unposed:.3} | {:.3} ± {:.3} | {gt_posed:.3} | {:.4} ± {:.4} |\n",
            err.0, err.1, p95.0, p95.1, unposed.0, unposed.1, posed.0, posed.1, loss.0, loss.1
        ));
        rows.push([err, unposed, posed, (gt_unposed, 0.0)]);
        for s in runs {
            csv.push_str(&format!(
                "{},{},{},{},{},{},{},{},{}\n",
                s.window,
                s.seed,
                s.clothing_error_mm.mean,
                s.clothing_error_mm.p95,
                s.jitter_mm,
                s.ground_truth_jitter_mm,
                s.unposed_jitter_mm,
                s.ground_truth_unposed_jitter_mm,
                s.final_loss
            ));
        }
    }
    let w = |p: &Path, t: &str| geometry::io::write_atomic(p, t.as_bytes());
    w(&dir.join("ablation.md"), &md)?;
    w(&dir.join("ablation.csv"), &csv)?;
    let labels: Vec<String> = windows.iter().map(|l| l.to_string()).collect();
    let names = ["clothing error (mm)", "unposed jitter (mm)", "posed jitter (mm)", "targets' unposed jitter (mm)"];
    let series: Vec<(&str, Vec<f64>)> =
        names.iter().enumerate().map(|(k, n)| (*n, rows.iter().map(|r| r[k].0).collect())).collect();
    let errors: Vec<Vec<f64>> = (0..names.len()).map(|k| rows.iter().map(|r| r[k].1).collect()).collect();
    crate::score::plot::plot_bars(
        &format!("temporal-window ablation: held-out frames, driven by pose ({seeds} seeds, ±1 sd)"),
        &labels,
        "window L (frames)",
        &series,
        Some(&errors),
        "mm",
        &dir.join("ablation.png"),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_standard_deviation() {
        assert_eq!(mean_std(&[1.0, 2.0, 3.0]), (2.0, 1.0));
        assert_eq!(mean_std(&[4.0]), (4.0, 0.0));
    }
}
