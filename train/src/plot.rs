//! Loss curves as PNG, drawn by hand (no font dependency): one image per metric, log-scaled y,
//! a light grid at every power of ten, the curve and its running mean.

use data::image::Image8;
use std::path::Path;

const W: usize = 640;
const H: usize = 360;
const MARGIN: usize = 24;

fn put(im: &mut Image8, x: usize, y: usize, c: [u8; 3]) {
    if x < im.width && y < im.height {
        let i = (y * im.width + x) * 3;
        im.data[i..i + 3].copy_from_slice(&c);
    }
}

fn line(im: &mut Image8, (x0, y0): (f32, f32), (x1, y1): (f32, f32), c: [u8; 3]) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    for k in 0..=n {
        let t = k as f32 / n as f32;
        put(im, (x0 + (x1 - x0) * t).round() as usize, (y0 + (y1 - y0) * t).round() as usize, c);
    }
}

/// Draws `values` (one per iteration) into a PNG; non-positive and non-finite values are skipped.
pub fn plot_curve(values: &[f64], path: &Path) -> data::Result<()> {
    let mut im = Image8::new(W, H, 3);
    im.data.fill(255);
    let good: Vec<(usize, f64)> =
        values.iter().enumerate().filter(|(_, v)| v.is_finite() && **v > 0.0).map(|(i, v)| (i, v.log10())).collect();
    let (x0, x1, y0, y1) = (MARGIN as f32, (W - MARGIN) as f32, (H - MARGIN) as f32, MARGIN as f32);
    // Axes.
    line(&mut im, (x0, y0), (x1, y0), [0, 0, 0]);
    line(&mut im, (x0, y0), (x0, y1), [0, 0, 0]);
    if good.len() >= 2 {
        let lo = good.iter().map(|p| p.1).fold(f64::INFINITY, f64::min).floor();
        let hi = good.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max).ceil().max(lo + 1.0);
        let n = values.len().max(2) - 1;
        let px = |i: usize| x0 + (x1 - x0) * i as f32 / n as f32;
        let py = |v: f64| y0 + (y1 - y0) * ((v - lo) / (hi - lo)) as f32;
        let mut d = lo;
        while d <= hi {
            line(&mut im, (x0 + 1.0, py(d)), (x1, py(d)), [220, 220, 220]);
            d += 1.0;
        }
        for w in good.windows(2) {
            line(&mut im, (px(w[0].0), py(w[0].1)), (px(w[1].0), py(w[1].1)), [150, 180, 230]);
        }
        // Running mean over 5 % of the run.
        let k = (good.len() / 20).max(1);
        let mean: Vec<(usize, f64)> =
            good.windows(k).map(|w| (w[w.len() - 1].0, w.iter().map(|p| p.1).sum::<f64>() / k as f64)).collect();
        for w in mean.windows(2) {
            line(&mut im, (px(w[0].0), py(w[0].1)), (px(w[1].0), py(w[1].1)), [200, 30, 30]);
        }
    }
    im.write(path)
}

/// Writes `RUN/plots/<metric>.png` for every loss column of `RUN/metrics.csv`; returns the count.
pub fn plot_run(run: &Path) -> data::Result<usize> {
    let path = run.join("metrics.csv");
    let cols = crate::metrics::read(&path).map_err(|e| data::DataError::io(&path, e))?;
    let mut n = 0;
    for (name, values) in cols.iter().filter(|(n, _)| n != "iteration" && n != "seconds") {
        if values.iter().any(|v| *v > 0.0) {
            plot_curve(values, &run.join("plots").join(format!("{name}.png")))?;
            n += 1;
        }
    }
    Ok(n)
}

/// Paired bars per entry (e.g. per window L: clothing error in blue, jitter in red), each
/// series scaled to its own maximum.
pub fn plot_bars(values: &[(f64, f64)], path: &Path) -> data::Result<()> {
    let mut im = Image8::new(W, H, 3);
    im.data.fill(255);
    let (x0, y0, y1) = (MARGIN as f32, (H - MARGIN) as f32, MARGIN as f32);
    line(&mut im, (x0, y0), ((W - MARGIN) as f32, y0), [0, 0, 0]);
    let max_a = values.iter().map(|v| v.0).fold(1e-12, f64::max);
    let max_b = values.iter().map(|v| v.1).fold(1e-12, f64::max);
    let slot = (W - 2 * MARGIN) as f32 / values.len().max(1) as f32;
    for (i, (a, b)) in values.iter().enumerate() {
        for (k, (v, max, c)) in [(a, max_a, [60, 110, 200]), (b, max_b, [200, 60, 60])].into_iter().enumerate() {
            let h = if v.is_finite() { (*v / max) as f32 * (y0 - y1) } else { 0.0 };
            let left = x0 + slot * i as f32 + slot * (0.15 + 0.35 * k as f32);
            for x in left as usize..(left + slot * 0.3) as usize {
                line(&mut im, (x as f32, y0 - 1.0), (x as f32, y0 - h), c);
            }
        }
    }
    im.write(path)
}
