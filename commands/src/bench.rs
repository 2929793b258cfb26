use super::{BodyArgs, progress_bar};
use models::wn_conv2d::ConvMethod;
use std::path::PathBuf;
use train::fit::bench_step::{StepBenchOptions, bench_step};

#[derive(clap::Args)]
pub struct BenchStepArgs {
    /// Training config whose networks are timed: TOML, or a run's config.json (or its folder).
    #[arg(long, default_value = "configs/small.toml")]
    pub config: PathBuf,
    /// Batch size.
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    /// Timed steps (after `--warmup` untimed ones).
    #[arg(long, default_value_t = 10)]
    pub iterations: usize,
    /// Untimed steps before the timed ones.
    #[arg(long, default_value_t = 2)]
    pub warmup: usize,
    /// How Flex computes the convolutions: fused (default), fused-gemm (fused, the thin layers
    /// by GEMM instead of the direct convolution), im2col or native (Burn's ops; for comparison).
    #[arg(long, default_value = "fused", value_parser = ["fused", "fused-gemm", "im2col", "native"])]
    pub conv: String,
    /// Write the step's networks, gather tables and sizes into this folder before timing, for
    /// the PyTorch port's step of the same networks (`python -m twolayer.bench DIR`).
    #[arg(long)]
    pub export: Option<PathBuf>,
    #[command(flatten)]
    pub body: BodyArgs,
}

pub fn run(a: BenchStepArgs) -> anyhow::Result<()> {
    let cfg = super::training_config(&a.config)?;
    let body = a.body.load()?;
    let conv = match a.conv.as_str() {
        "im2col" => ConvMethod::Im2col,
        "native" => ConvMethod::Native,
        _ => ConvMethod::Fused,
    };
    models::cpu_conv::set_direct(a.conv != "fused-gemm");
    let opts = StepBenchOptions {
        batch: a.batch,
        iterations: a.iterations,
        warmup: a.warmup,
        backend: super::backend(),
        conv,
        export: a.export.clone(),
    };
    let bar = progress_bar(0, "bench-step");
    let r = bench_step(&cfg, &body, &opts, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let threads = std::thread::available_parallelism().map_or(0, |n| n.get());
    crate::say!(
        "{}: two-layer training step (Eq. 1 + 2, backward, AdamW), {} parameters, batch {}, {:?} ({} convolutions), {} threads",
        a.config.display(),
        r.parameters,
        a.batch,
        super::backend(),
        a.conv,
        threads
    );
    crate::say!(
        "{} steps after {} warm-ups: median {:.1} ms, min {:.1} ms, CPU {:.1} ms per step, peak RSS {:.0} MB",
        a.iterations,
        a.warmup,
        r.median_ms(),
        r.min_ms(),
        r.cpu_ms,
        r.peak_rss_mb
    );
    let [f, b, u] = r.phase_median_ms();
    crate::say!(
        "medians by phase: random batch + forward + loss {f:.1} ms, backward {b:.1} ms, AdamW update {u:.1} ms"
    );
    let mut conv_rates = None;
    if r.conv_macs > 0 {
        // The peak, measured now on the same threads: 1024² × 1024² SGEMM by the `gemm` crate.
        let peak = models::cpu_conv::sgemm_peak_gflops(1024, 5);
        let rate = r.conv_gflops();
        conv_rates = Some((rate, peak));
        crate::say!(
            "convolutions: {:.2} GFLOP per step (forward + backward), {rate:.1} GFLOP/s over the fastest step; SGEMM peak {peak:.1} GFLOP/s on {} threads (1024³, gemm crate): {:.0} %",
            2.0 * r.conv_macs as f64 / 1e9,
            rayon::current_num_threads(),
            100.0 * rate / peak
        );
    }
    super::report(&serde_json::json!({
        "config": a.config, "parameters": r.parameters, "batch": a.batch, "device": super::backend(),
        "conv": a.conv, "threads": threads, "steps": a.iterations, "warmup": a.warmup,
        "step_ms_median": r.median_ms(), "step_ms_min": r.min_ms(), "cpu_ms": r.cpu_ms, "peak_rss_mb": r.peak_rss_mb,
        "phase_median_ms": {"forward": f, "backward": b, "update": u},
        "conv_gflop_per_step": 2.0 * r.conv_macs as f64 / 1e9,
        "conv_gflops": conv_rates.map(|c| c.0), "sgemm_peak_gflops": conv_rates.map(|c| c.1),
    }))?;
    Ok(())
}
