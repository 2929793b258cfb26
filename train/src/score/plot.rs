//! Plots as PNG with text (the bundled DejaVu Sans, rasterised by `ab_glyph`): a title, axis
//! labels, tick values, a legend. Loss curves ([`plot_curve`], one per metric of a run) on a
//! log-scaled y axis when they span more than a decade, the raw values beside a running mean;
//! grouped bars ([`plot_bars`], the window ablation) with a value axis.

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use data::image::Image8;
use std::path::Path;

/// Width of every plot (pixels).
pub const WIDTH: usize = 800;
/// Height of every plot (pixels).
pub const HEIGHT: usize = 480;
/// The plot area: left, top, right, bottom margins in pixels.
pub const MARGINS: (usize, usize, usize, usize) = (84, 44, 24, 56);

const FONT: &[u8] = include_bytes!("../../../data/assets/fonts/DejaVuSans.ttf");
const BLACK: [u8; 3] = [0, 0, 0];
const GRID: [u8; 3] = [225, 225, 225];
const RAW: [u8; 3] = [150, 180, 230];
const MEAN: [u8; 3] = [200, 30, 30];
const SERIES: [[u8; 3]; 4] = [[60, 110, 200], [200, 60, 60], [60, 160, 80], [150, 90, 190]];

#[derive(Clone, Copy)]
enum Align {
    Left,
    Centre,
    Right,
}

struct Canvas {
    im: Image8,
    font: FontRef<'static>,
}

impl Canvas {
    fn new() -> Canvas {
        let mut im = Image8::new(WIDTH, HEIGHT, 3);
        im.data.fill(255);
        Canvas { im, font: FontRef::try_from_slice(FONT).expect("the bundled font parses") }
    }

    fn blend(&mut self, x: i64, y: i64, c: [u8; 3], a: f32) {
        if x < 0 || y < 0 || x >= WIDTH as i64 || y >= HEIGHT as i64 {
            return;
        }
        let i = (y as usize * WIDTH + x as usize) * 3;
        for k in 0..3 {
            let old = self.im.data[i + k] as f32;
            self.im.data[i + k] = (old + (c[k] as f32 - old) * a.clamp(0.0, 1.0)).round() as u8;
        }
    }

    fn line(&mut self, (x0, y0): (f32, f32), (x1, y1): (f32, f32), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f32 / n as f32;
            self.blend((x0 + (x1 - x0) * t).round() as i64, (y0 + (y1 - y0) * t).round() as i64, c, 1.0);
        }
    }

    fn rect(&mut self, (x0, y0): (f32, f32), (x1, y1): (f32, f32), c: [u8; 3]) {
        for y in y0.min(y1).round() as i64..y0.max(y1).round() as i64 {
            for x in x0.min(x1).round() as i64..x0.max(x1).round() as i64 {
                self.blend(x, y, c, 1.0);
            }
        }
    }

    fn text_width(&self, s: &str, size: f32) -> f32 {
        let f = self.font.as_scaled(PxScale::from(size));
        s.chars().map(|ch| f.h_advance(f.glyph_id(ch))).sum()
    }

    /// `s` with its baseline at `y`, aligned at `x`; `vertical` turns it 90° (reading upwards,
    /// `x` then being the baseline and `y` the alignment point).
    fn text(&mut self, s: &str, x: f32, y: f32, size: f32, align: Align, vertical: bool) {
        let w = self.text_width(s, size);
        let start = match align {
            Align::Left => 0.0,
            Align::Centre => -w / 2.0,
            Align::Right => -w,
        };
        let f = self.font.as_scaled(PxScale::from(size));
        let mut pen = start;
        let mut coverage: Vec<(i64, i64, f32)> = Vec::new();
        for ch in s.chars() {
            let id = f.glyph_id(ch);
            let glyph = id.with_scale_and_position(size, point(pen, 0.0));
            pen += f.h_advance(id);
            if let Some(og) = self.font.outline_glyph(glyph) {
                let b = og.px_bounds();
                og.draw(|gx, gy, a| coverage.push((b.min.x as i64 + gx as i64, b.min.y as i64 + gy as i64, a)));
            }
        }
        for (gx, gy, a) in coverage {
            let (px, py) = if vertical { (x as i64 + gy, y as i64 - gx) } else { (x as i64 + gx, y as i64 + gy) };
            self.blend(px, py, BLACK, a);
        }
    }
}

/// "Nice" tick values covering [lo, hi]: steps of 1, 2 or 5 × 10^k, about `n` of them.
fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() * step;
    (0..).map(|k| first + k as f64 * step).take_while(|v| *v <= hi + step * 1e-9).collect()
}

fn label(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else if a >= 100.0 || v.fract() == 0.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        let digits = (-a.log10().floor()) as usize;
        format!("{v:.digits$}")
    }
}

/// The frame: title, axis labels, the plot area's box; returns the area (x0, y_top, x1, y_bottom).
fn frame(c: &mut Canvas, title: &str, x_label: &str, y_label: &str) -> (f32, f32, f32, f32) {
    let (l, t, r, b) = MARGINS;
    let area = (l as f32, t as f32, (WIDTH - r) as f32, (HEIGHT - b) as f32);
    c.text(title, WIDTH as f32 / 2.0, 28.0, 18.0, Align::Centre, false);
    c.text(x_label, (area.0 + area.2) / 2.0, HEIGHT as f32 - 12.0, 14.0, Align::Centre, false);
    c.text(y_label, 20.0, (area.1 + area.3) / 2.0, 14.0, Align::Centre, true);
    area
}

fn outline(c: &mut Canvas, (x0, y0, x1, y1): (f32, f32, f32, f32)) {
    for (a, b) in [((x0, y1), (x1, y1)), ((x0, y0), (x0, y1)), ((x0, y0), (x1, y0)), ((x1, y0), (x1, y1))] {
        c.line(a, b, BLACK);
    }
}

fn legend(c: &mut Canvas, area: (f32, f32, f32, f32), entries: &[(&str, [u8; 3])]) {
    let w = entries.iter().map(|(s, _)| c.text_width(s, 13.0)).fold(0.0, f32::max) + 40.0;
    let (x, mut y) = (area.2 - w - 8.0, area.1 + 10.0);
    c.rect((x - 6.0, y - 6.0), (x + w, y + 20.0 * entries.len() as f32 - 2.0), [250, 250, 250]);
    for (s, col) in entries {
        c.rect((x, y + 4.0), (x + 24.0, y + 8.0), *col);
        c.text(s, x + 30.0, y + 11.0, 13.0, Align::Left, false);
        y += 20.0;
    }
}

/// One metric per iteration (`values[i]` after iteration `i + 1`): title, axes, ticks, the raw
/// values and their running mean over 5 % of the run. Non-finite values are skipped, and so are
/// non-positive ones on a log axis (used when the values span more than a decade).
pub fn plot_curve(values: &[f64], title: &str, y_label: &str, path: &Path) -> data::Result<()> {
    let mut c = Canvas::new();
    let finite: Vec<(usize, f64)> = values.iter().copied().enumerate().filter(|(_, v)| v.is_finite()).collect();
    let positive = finite.iter().all(|p| p.1 > 0.0);
    let (lo, hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let log = positive && finite.len() >= 2 && hi / lo > 10.0;
    let y_label = if log { format!("{y_label} (log scale)") } else { y_label.to_string() };
    let area = frame(&mut c, title, "iteration", &y_label);
    let (x0, y0, x1, y1) = area;
    if finite.len() >= 2 {
        let tr = |v: f64| if log { v.log10() } else { v };
        let (lo, hi) = if log {
            (lo.log10().floor(), hi.log10().ceil().max(lo.log10().floor() + 1.0))
        } else {
            let pad = ((hi - lo) * 0.05).max(1e-9);
            (lo - pad, hi + pad)
        };
        let n = values.len().max(2);
        let px = |i: f64| x0 + (x1 - x0) * ((i - 1.0) / (n - 1) as f64) as f32;
        let py = |v: f64| y1 - (y1 - y0) * ((tr(v) - lo) / (hi - lo)) as f32;
        let y_ticks: Vec<f64> =
            if log { (lo as i64..=hi as i64).map(|d| 10f64.powi(d as i32)).collect() } else { ticks(lo, hi, 6) };
        for v in y_ticks {
            let y = py(v);
            c.line((x0 + 1.0, y), (x1 - 1.0, y), GRID);
            c.line((x0 - 5.0, y), (x0, y), BLACK);
            c.text(&label(v), x0 - 8.0, y + 4.0, 12.0, Align::Right, false);
        }
        for i in ticks(1.0, n as f64, 6) {
            let x = px(i);
            c.line((x, y1), (x, y1 + 5.0), BLACK);
            c.text(&label(i), x, y1 + 20.0, 12.0, Align::Centre, false);
        }
        let shown: Vec<(usize, f64)> = finite.iter().copied().filter(|p| !log || p.1 > 0.0).collect();
        for w in shown.windows(2) {
            c.line((px(w[0].0 as f64 + 1.0), py(w[0].1)), (px(w[1].0 as f64 + 1.0), py(w[1].1)), RAW);
        }
        let k = (shown.len() / 20).max(1);
        let mean: Vec<(usize, f64)> = shown
            .windows(k)
            .map(|w| {
                let m = w.iter().map(|p| tr(p.1)).sum::<f64>() / k as f64;
                (w[k - 1].0, if log { 10f64.powf(m) } else { m })
            })
            .collect();
        for w in mean.windows(2) {
            c.line((px(w[0].0 as f64 + 1.0), py(w[0].1)), (px(w[1].0 as f64 + 1.0), py(w[1].1)), MEAN);
        }
    }
    outline(&mut c, area);
    legend(&mut c, area, &[("per iteration", RAW), ("running mean (5 % of the run)", MEAN)]);
    c.im.write(path)
}

/// Writes `RUN/plots/<metric>.png` for every loss column of `RUN/metrics.csv`; returns the count.
pub fn plot_run(run: &Path) -> data::Result<usize> {
    let path = run.join("metrics.csv");
    let cols = crate::run::metrics::read(&path).map_err(|e| data::DataError::io(&path, e))?;
    let name = run.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut n = 0;
    for (metric, values) in cols.iter().filter(|(n, _)| n != "iteration" && n != "seconds") {
        if values.iter().any(|v| *v != 0.0 && v.is_finite()) {
            let title = format!("{metric} — {name}");
            plot_curve(values, &title, metric, &run.join("plots").join(format!("{metric}.png")))?;
            n += 1;
        }
    }
    Ok(n)
}

/// Grouped bars: one group per category, one bar per series (`(name, values)`), on one value
/// axis from 0, with tick values, the categories under the groups and a legend.
pub fn plot_bars(
    title: &str,
    categories: &[String],
    x_label: &str,
    series: &[(&str, Vec<f64>)],
    errors: Option<&[Vec<f64>]>,
    y_label: &str,
    path: &Path,
) -> data::Result<()> {
    let mut c = Canvas::new();
    let area = frame(&mut c, title, x_label, y_label);
    let (x0, y0, x1, y1) = area;
    let err = |k: usize, i: usize| errors.and_then(|e| e.get(k)?.get(i).copied()).filter(|e| e.is_finite() && *e > 0.0);
    let max = series
        .iter()
        .enumerate()
        .flat_map(|(k, (_, v))| v.iter().enumerate().map(move |(i, x)| (k, i, *x)))
        .filter(|(_, _, v)| v.is_finite())
        .map(|(k, i, v)| v + err(k, i).unwrap_or(0.0))
        .fold(0.0, f64::max);
    // Headroom above the bars for the legend, one line per series.
    let room = 1.15 + 0.08 * series.len() as f64;
    let top = ticks(0.0, max.max(1e-9) * room, 6);
    let hi = top.last().copied().unwrap_or(1.0).max(max * room).max(1e-9);
    let py = |v: f64| y1 - (y1 - y0) * (v / hi) as f32;
    for v in ticks(0.0, hi, 6) {
        let y = py(v);
        c.line((x0 + 1.0, y), (x1 - 1.0, y), GRID);
        c.line((x0 - 5.0, y), (x0, y), BLACK);
        c.text(&label(v), x0 - 8.0, y + 4.0, 12.0, Align::Right, false);
    }
    let slot = (x1 - x0) / categories.len().max(1) as f32;
    let bar = slot * 0.8 / series.len().max(1) as f32;
    for (i, cat) in categories.iter().enumerate() {
        let left = x0 + slot * i as f32 + slot * 0.1;
        for (k, (_, values)) in series.iter().enumerate() {
            if let Some(v) = values.get(i).filter(|v| v.is_finite()) {
                let bx = left + bar * k as f32;
                c.rect((bx + 1.0, py(*v)), (bx + bar - 1.0, y1), SERIES[k % SERIES.len()]);
                if let Some(e) = err(k, i) {
                    // ±e whisker with caps.
                    let (mx, lo, hi) = (bx + bar / 2.0, py((v - e).max(0.0)), py(v + e));
                    let cap = (bar * 0.25).max(2.0);
                    c.line((mx, lo), (mx, hi), BLACK);
                    c.line((mx - cap, lo), (mx + cap, lo), BLACK);
                    c.line((mx - cap, hi), (mx + cap, hi), BLACK);
                }
            }
        }
        c.text(cat, x0 + slot * (i as f32 + 0.5), y1 + 20.0, 12.0, Align::Centre, false);
    }
    outline(&mut c, area);
    let entries: Vec<(&str, [u8; 3])> =
        series.iter().enumerate().map(|(k, (n, _))| (*n, SERIES[k % SERIES.len()])).collect();
    legend(&mut c, area, &entries);
    c.im.write(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pixels darker than the light grid inside a region (x0..x1, y0..y1).
    fn ink(im: &Image8, (x0, y0, x1, y1): (usize, usize, usize, usize)) -> usize {
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|&(x, y)| im.data[(y * im.width + x) * 3..][..3].iter().all(|&v| v < 120))
            .count()
    }

    #[test]
    fn curves_and_bars_have_text_in_their_title_axis_and_tick_regions() {
        let dir = tempfile::tempdir().unwrap();
        let (l, t, r, b) = MARGINS;
        let curve = dir.path().join("loss.png");
        let values: Vec<f64> = (0..500).map(|i| 100.0 * (-(i as f64) / 80.0).exp() + 0.05).collect();
        plot_curve(&values, "total — run", "total", &curve).unwrap();
        let bars = dir.path().join("bars.png");
        let cats: Vec<String> = ["1", "3", "8", "15"].iter().map(|s| s.to_string()).collect();
        let series = [("clothing error (mm)", vec![7.8, 7.9, 8.1, 8.0]), ("jitter (mm)", vec![12.1, 11.8, 12.6, 12.0])];
        let errors = [vec![0.1, 0.2, 0.1, 0.3], vec![0.5, 0.4, 0.6, 0.2]];
        plot_bars("window ablation", &cats, "window L (frames)", &series, Some(&errors), "mm", &bars).unwrap();
        for p in [&curve, &bars] {
            let im = Image8::read(p).unwrap();
            assert_eq!((im.width, im.height), (WIDTH, HEIGHT));
            let title = ink(&im, (0, 0, WIDTH, t - 14));
            let x_axis = ink(&im, (l, HEIGHT - b + 8, WIDTH - r, HEIGHT));
            let y_axis = ink(&im, (0, t, l - 4, HEIGHT - b));
            let plot = ink(&im, (l + 2, t + 2, WIDTH - r - 2, HEIGHT - b - 2));
            assert!(title > 100 && x_axis > 100 && y_axis > 60 && plot > 50, "{p:?}: {title} {x_axis} {y_axis} {plot}");
        }
        // The log axis: decades from 1e-2 to 1e2 labelled; an empty curve still gets its frame.
        assert_eq!(label(0.01), "0.01");
        assert_eq!(label(100.0), "100");
        assert_eq!(label(2.5), "2.5");
        assert_eq!(label(1e-5), "1e-5");
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        plot_curve(&[], "empty", "total", &dir.path().join("empty.png")).unwrap();
    }
}
