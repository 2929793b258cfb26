use models::cpu_conv::kernel::{ConvShape, backward, forward};
use std::time::Instant;
fn main() {
    for (b, c, h, co, k, st, g) in [
        (4usize, 16usize, 64usize, 16usize, 3usize, 1usize, 1usize),
        (4, 32, 32, 32, 3, 1, 2),
        (4, 64, 16, 64, 3, 1, 2),
        (4, 16, 64, 32, 3, 2, 1),
    ] {
        let s = ConvShape::new([b, c, h, h], [co, c / g, k, k], st, 1, g);
        let x: Vec<f32> = (0..b * c * h * h).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
        let w: Vec<f32> = (0..co * c / g * k * k).map(|i| ((i * 104729) % 1000) as f32 / 1000.0 - 0.5).collect();
        let [_, _, ho, wo] = s.output_dims();
        let bias = vec![0.1f32; co * ho * wo];
        let flops = 2.0 * (b * co * (c / g) * k * k * ho * wo) as f64;
        let mut best = [f64::INFINITY; 4];
        for _ in 0..20 {
            let t = Instant::now();
            let y = forward(&s, &x, &w, &bias, 0.2);
            let t1 = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let _ = backward(&s, &x, &w, &y, &y, 0.2, [false, true, false]);
            let t2 = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let _ = backward(&s, &x, &w, &y, &y, 0.2, [true, false, false]);
            let t3 = t.elapsed().as_secs_f64();
            best = [best[0].min(t1), best[1].min(t2), best[2].min(t3), 0.0];
        }
        println!(
            "{c}->{co} {h}² k{k} s{st} g{g}: fwd {:.2} ms ({:.1} GF/s), dW {:.2} ms ({:.1}), dX {:.2} ms ({:.1})",
            best[0] * 1e3,
            flops / best[0] / 1e9,
            best[1] * 1e3,
            flops / best[1] / 1e9,
            best[2] * 1e3,
            flops / best[2] / 1e9
        );
    }
}
