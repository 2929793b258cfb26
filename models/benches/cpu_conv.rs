//! The fused CPU convolution's kernels (`models::cpu_conv::kernel`) one layer at a time: ms and
//! GFLOP/s (2 · B · Co · C/g · k² · Ho · Wo per pass) of the forward, the weight gradient and the
//! input gradient, at the `small` config's layer shapes and the `quality` config's thin 128² and
//! 256² ones, batch 4, on plain slices (no Burn); the layers the direct convolution takes also
//! with it turned off (the GEMM path), in the same process. `cargo bench -p twolayer-models
//! --bench cpu_conv --profile dev` prints a Markdown table (best of 20 runs each).

use models::cpu_conv::kernel::{ConvShape, backward, forward};
use std::time::Instant;

fn best(mut f: impl FnMut()) -> f64 {
    (0..20)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    println!("| layer (batch 4) | forward ms (GFLOP/s) | weight gradient ms (GFLOP/s) | input gradient ms (GFLOP/s) |");
    println!("|---|---|---|---|");
    // (in, out, size, kernel, stride, groups): trunk levels of `small`, a stride-2 encoder layer,
    // and `quality`'s texture and view branches at 128² and 256² with their output layer.
    let direct = |on: bool| models::cpu_conv::set_direct(on);
    for (path, (c, co, h, k, st, g)) in [
        (16, 16, 64, 3, 1, 1),
        (32, 32, 32, 3, 1, 2),
        (64, 64, 16, 3, 1, 2),
        (16, 32, 64, 3, 2, 1),
        (32, 32, 32, 1, 1, 2),
        (16, 16, 128, 3, 1, 1),
        (16, 16, 256, 3, 1, 1),
        (8, 8, 256, 3, 1, 1),
        (16, 3, 256, 3, 1, 1),
    ]
    .into_iter()
    .flat_map(|l| [("", l), (" (GEMM path)", l)])
    .filter(|(path, l)| path.is_empty() || (l.4 == 1 && l.2 >= 128))
    {
        direct(path.is_empty());
        let b = 4;
        let s = ConvShape::new([b, c, h, h], [co, c / g, k, k], st, (k - 1) / 2, g);
        let x: Vec<f32> = (0..b * c * h * h).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
        let w: Vec<f32> = (0..co * c / g * k * k).map(|i| ((i * 104729) % 1000) as f32 / 1000.0 - 0.5).collect();
        let [_, _, ho, wo] = s.output_dims();
        let bias = vec![0.1f32; co * ho * wo];
        let flops = 2.0 * (b * co * (c / g) * k * k * ho * wo) as f64;
        let y = forward(&s, &x, &w, &bias, 0.2);
        let t = [
            best(|| drop(forward(&s, &x, &w, &bias, 0.2))),
            best(|| drop(backward(&s, &x, &w, &y, &y, 0.2, [false, true, false]))),
            best(|| drop(backward(&s, &x, &w, &y, &y, 0.2, [true, false, false]))),
        ];
        let cell = |t: f64| format!("{:.2} ({:.0})", t * 1e3, flops / t / 1e9);
        println!(
            "| {c}→{co} {h}² {k}×{k} stride {st} groups {g}{path} | {} | {} | {} |",
            cell(t[0]),
            cell(t[1]),
            cell(t[2])
        );
    }
    direct(true);
}
