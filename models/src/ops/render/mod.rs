//! A differentiable two-layer mesh renderer in Burn: each layer's posed mesh (world mm) with its
//! texture seen by a batch of calibrated cameras, composited by depth (the paper's Eq. 4, in the
//! project's reading below). Backend-agnostic: the same code runs on flex and wgpu; only the
//! visibility is computed on the host.
//!
//! # Pipeline (per layer, nvdiffrast's decomposition)
//! 1. **Visibility** ([`visibility`](mod@visibility)): the geometry crate's z-buffer rasteriser gives the triangle
//!    each pixel sees — no gradient, like any rasteriser.
//! 2. **Barycentrics** recomputed in Burn from the projected vertices: screen-space `l_k` of the
//!    pixel centre (edge functions over the signed area), then perspective-correct
//!    `b_k = (l_k / z_k) / Σ_j l_j / z_j` and depth `z = 1 / Σ_j l_j / z_j` (camera z, mm).
//!    Gradients reach the vertex positions through them (nvdiffrast's `interpolate`).
//! 3. **Texture**: UVs interpolated with `b_k`, then a bilinear lookup with clamp-to-edge, texel
//!    `(x, y)` centred at `u = (x + ½) / T`, `v = 1 − (y + ½) / T` (row 0 at the top, v up, as
//!    [`geometry::uv`]), written as four gathers weighted by the fractional texel position, so
//!    gradients reach both the texture and (through the UVs) the vertices. With a texel mask
//!    (the UV layout's covered texels: an atlas has empty space around its islands, which a
//!    decoder never learns and an unwrapped photo never fills) the four weights are renormalised
//!    over the valid texels, so that an island's border does not bleed the empty texels' values.
//! 4. **Antialiasing** ([`visibility`](mod@visibility) picks the pairs): nvdiffrast's analytic method, chosen
//!    over DRTK's edge-gradient estimator because it changes the forward image too (the
//!    silhouette is antialiased, the gradient is the gradient of what is drawn, so a finite
//!    difference can check it) and needs nothing but gathers. For each pair of neighbouring pixels
//!    `(p, q)` across a silhouette edge of `p`'s (front) triangle, the edge crosses the segment
//!    between their centres at `t`, a differentiable function of the edge's two projected
//!    vertices; a 1-pixel box filter along the segment covers `q` by `p`'s surface over
//!    `max(0, t − ½)` and `p` by `q`'s over `max(0, ½ − t)`, so the covered pixel's values move
//!    that share towards the other's. Values are premultiplied colour, coverage and
//!    coverage × depth, so coverage (the mask) and depth are antialiased with the colour.
//!
//! # Two-layer compositing (Eq. 4, the project's reading)
//! The main paper's Eq. 4 is not in our documents; the seed gives its constant, a depth falloff
//! `c = 10 mm` ([`RendererConfig::depth_falloff_mm`]). Per pixel, with the body's and clothing's
//! antialiased premultiplied colours `P_b`, `P_c`, coverages `a_b`, `a_c` and depths `d_b`, `d_c`:
//!
//! ```text
//! s = σ((d_b − d_c) / c)                          soft "clothing in front"
//! over(X, Y) = P_X + (1 − a_X) · P_Y
//! P = s · over(clothing, body) + (1 − s) · over(body, clothing)
//! a = a_b + a_c − a_b · a_c
//! image = P + (1 − a) · background
//! ```
//!
//! Clothing in front of the body by `≫ c` shows the clothing (and the body through its
//! antialiased outline); a body vertex pushed through the clothing shows through smoothly, 50 %
//! at equal depths. Where only one layer covers a pixel `s` has no effect (`over(X, ∅) =
//! over(∅, X)`). With one layer (`clothing = None`) `image = P_b + (1 − a_b) · background`.
//!
//! Colours are in the textures' units (the renderer does no shading: an avatar's texture is
//! already its view-dependent appearance × shadow).

pub mod mesh;
pub mod visibility;

use burn::config::Config;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, IndexingUpdateOp, Int, Tensor, TensorData};
use geometry::Vec3;
use geometry::camera::Camera;
pub use mesh::RenderMesh;
use visibility::{Visibility, visibility};

/// Configuration of a [`Renderer`].
#[derive(Config, Debug, PartialEq)]
pub struct RendererConfig {
    /// Eq. 4's depth falloff `c` (mm; seed §2.1: 10).
    #[config(default = 10.0)]
    pub depth_falloff_mm: f64,
    /// Antialias silhouettes (needed for silhouette gradients).
    #[config(default = true)]
    pub antialias: bool,
    /// Background colour, one value per texture channel, in the textures' units.
    #[config(default = "vec![0.0, 0.0, 0.0]")]
    pub background: Vec<f32>,
    /// Samples per pixel side: drawn at `n ×` the cameras' resolution, then each pixel the mean
    /// of its `n × n` samples (a camera's pixel integrates over its area; the texture is then
    /// filtered over the pixel too). 1 draws at the cameras' resolution.
    #[config(default = 1)]
    pub supersample: usize,
}

impl RendererConfig {
    /// The renderer of this configuration.
    pub fn init(&self) -> Renderer {
        Renderer { config: self.clone() }
    }
}

/// The differentiable two-layer mesh renderer: host visibility, then shading, antialiasing and
/// Eq. 4's compositing in Burn.
#[derive(Clone, Debug)]
pub struct Renderer {
    /// Its configuration.
    pub config: RendererConfig,
}

/// One layer to draw: its topology, posed vertices `[B, V, 3]` (world, mm), texture
/// `[B, C, T, T]` and optionally which texels are valid, `[B or 1, 1, T, T]` (1 valid, 0 not).
pub struct LayerScene<'a> {
    /// The layer's topology.
    pub mesh: &'a RenderMesh,
    /// Posed vertices `[B, V, 3]`, world mm.
    pub vertices: Tensor<3>,
    /// Texture `[B, C, T, T]` in the textures' units.
    pub texture: Tensor<4>,
    /// Valid texels `[B or 1, 1, T, T]` (1 valid, 0 not); `None`: all valid.
    pub texel_mask: Option<Tensor<4>>,
}

/// One layer seen by the cameras, antialiased.
#[derive(Clone, Debug)]
pub struct LayerImage {
    /// `[B, C, H, W]`, premultiplied by the coverage.
    pub colour: Tensor<4>,
    /// `[B, 1, H, W]` in [0, 1].
    pub coverage: Tensor<4>,
    /// `[B, 1, H, W]` camera depth (mm) of what the layer shows; 0 where it covers nothing.
    pub depth: Tensor<4>,
}

/// The composite of the layers over the background.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// `[B, C, H, W]` the composite over the background.
    pub image: Tensor<4>,
    /// `[B, 1, H, W]` coverage of the subject (both layers).
    pub coverage: Tensor<4>,
    /// Body, then clothing when it was drawn.
    pub layers: Vec<LayerImage>,
}

/// `[B, C, n H, n W]` → `[B, C, H, W]`: each pixel the mean of its `n × n` block.
fn box_filter(x: Tensor<4>, n: usize) -> Tensor<4> {
    let [b, c, hn, wn] = x.dims();
    let (h, w) = (hn / n, wn / n);
    x.reshape([b * c * h, n, w, n]).mean_dim(3).mean_dim(1).reshape([b, c, h, w])
}

/// `(b − a) × (p − a)` of `[N, 2]` points, `[N, 1]`.
fn cross2(a: Tensor<2>, b: Tensor<2>, p: Tensor<2>) -> Tensor<2> {
    let ab = b - a.clone();
    let ap = p - a;
    let x = |t: &Tensor<2>| t.clone().narrow(1, 0, 1);
    let y = |t: &Tensor<2>| t.clone().narrow(1, 1, 1);
    x(&ab) * y(&ap) - y(&ab) * x(&ap)
}

fn ints(v: Vec<i64>, device: &Device) -> Tensor<1, Int> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), device)
}

fn points(v: &[[f32; 2]], device: &Device) -> Tensor<2> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v.iter().flatten().copied().collect::<Vec<f32>>(), [n, 2]), device)
}

/// Host copy of `[B, V, 3]` vertices.
pub fn host_vertices(vertices: &Tensor<3>) -> Vec<Vec<Vec3>> {
    let [_, v, _] = vertices.dims();
    let flat: Vec<f32> = vertices.clone().into_data().try_into_vec::<f32>().expect("f32 vertices");
    flat.chunks(3 * v.max(1)).map(|s| s.chunks(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect()).collect()
}

/// World → screen: `[B, V, 2]` pixel positions and `[B, V, 1]` camera depths (mm).
pub fn project(cameras: &[Camera], vertices: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
    let device = vertices.device();
    let b = cameras.len();
    let rt: Vec<f32> = cameras.iter().flat_map(|c| (0..9).map(|k| c.rotation[k % 3][k / 3])).collect();
    let t: Vec<f32> = cameras.iter().flat_map(|c| c.translation).collect();
    let f: Vec<f32> = cameras.iter().flat_map(|c| [c.fx, c.fy]).collect();
    let cc: Vec<f32> = cameras.iter().flat_map(|c| [c.cx, c.cy]).collect();
    let rt = Tensor::<3>::from_data(TensorData::new(rt, [b, 3, 3]), &device);
    let t = Tensor::<3>::from_data(TensorData::new(t, [b, 1, 3]), &device);
    let f = Tensor::<3>::from_data(TensorData::new(f, [b, 1, 2]), &device);
    let cc = Tensor::<3>::from_data(TensorData::new(cc, [b, 1, 2]), &device);
    let cam = vertices.matmul(rt) + t;
    let z = cam.clone().narrow(2, 2, 1);
    let screen = cam.narrow(2, 0, 2) / z.clone() * f + cc;
    (screen, z)
}

impl Renderer {
    /// Draws one layer into `cameras` (one per sample, all of one size).
    pub fn render_layer(&self, cameras: &[Camera], layer: &LayerScene) -> LayerImage {
        let vis = visibility(layer.mesh, cameras, &host_vertices(&layer.vertices), self.config.antialias);
        self.shade(cameras, layer, &vis)
    }

    /// The differentiable half of [`Self::render_layer`], for a visibility computed beforehand.
    pub fn shade(&self, cameras: &[Camera], layer: &LayerScene, vis: &Visibility) -> LayerImage {
        let device = layer.vertices.device();
        let [b, v, _] = layer.vertices.dims();
        let [tb, c, ts, ts2] = layer.texture.dims();
        assert_eq!((tb, ts), (b, ts2), "render: texture {:?} for {b} samples", layer.texture.dims());
        assert_eq!(cameras.len(), b, "render: {} cameras for {b} samples", cameras.len());
        let (w, h) = (vis.width, vis.height);
        let mut image = Tensor::<2>::zeros([b * h * w, c + 2], &device);
        let (screen, z) = project(cameras, layer.vertices.clone());
        let screen = screen.reshape([b * v, 2]);
        let z = z.reshape([b * v, 1]);
        let n = vis.face.len();
        if n > 0 {
            let mesh = layer.mesh;
            let corner = |k: usize| {
                let idx =
                    vis.sample.iter().zip(&vis.face).map(|(&s, &f)| s * v as i64 + mesh.faces[f as usize][k] as i64);
                ints(idx.collect(), &device)
            };
            let idx = [corner(0), corner(1), corner(2)];
            let s = idx.clone().map(|i| screen.clone().select(0, i));
            let zk = idx.map(|i| z.clone().select(0, i));
            let p = points(&vis.centre, &device);
            let area = cross2(s[0].clone(), s[1].clone(), s[2].clone());
            let l = [
                cross2(s[1].clone(), s[2].clone(), p.clone()),
                cross2(s[2].clone(), s[0].clone(), p.clone()),
                cross2(s[0].clone(), s[1].clone(), p),
            ];
            let wk: Vec<Tensor<2>> = l.into_iter().zip(zk).map(|(l, z)| l / area.clone() / z).collect();
            let inv_depth = wk[0].clone() + wk[1].clone() + wk[2].clone();
            let uv = (0..3)
                .map(|k| {
                    let uvs: Vec<[f32; 2]> =
                        vis.face.iter().map(|&f| mesh.corner_uvs[f as usize][k].to_array()).collect();
                    wk[k].clone() * points(&uvs, &device)
                })
                .reduce(|a, b| a + b)
                .expect("three corners")
                / inv_depth.clone();
            let colour = sample_texture(layer.texture.clone(), layer.texel_mask.clone(), uv, &vis.sample);
            let values = Tensor::cat(vec![colour, Tensor::ones([n, 1], &device), inv_depth.recip()], 1);
            image = image.select_assign(0, ints(vis.pixel.clone(), &device), values, IndexingUpdateOp::Add);
        }
        let pairs = &vis.pairs;
        if !pairs.is_empty() {
            let a = screen.clone().select(0, ints(pairs.edge_a.clone(), &device));
            let e = screen.select(0, ints(pairs.edge_b.clone(), &device));
            let ep = cross2(a.clone(), e.clone(), points(&pairs.centre_p, &device));
            let eq = cross2(a, e, points(&pairs.centre_q, &device));
            let t = ep.clone() / (ep - eq);
            let m = pairs.len();
            let sign = Tensor::<2>::from_data(TensorData::new(pairs.sign.clone(), [m, 1]), &device);
            let share = (t - 0.5) * sign;
            let dst = ints(pairs.dst.clone(), &device);
            let delta = share
                * (image.clone().select(0, ints(pairs.src.clone(), &device)) - image.clone().select(0, dst.clone()));
            image = image.select_assign(0, dst, delta, IndexingUpdateOp::Add);
        }
        let image = image.reshape([b, h, w, c + 2]).permute([0, 3, 1, 2]);
        let coverage = image.clone().narrow(1, c, 1);
        let depth = image.clone().narrow(1, c + 1, 1) / coverage.clone().clamp_min(1e-6);
        LayerImage { colour: image.narrow(1, 0, c), coverage, depth }
    }

    /// Eq. 4 (module doc): the body and, when given, the clothing over the background.
    pub fn composite(&self, body: LayerImage, clothing: Option<LayerImage>) -> Rendered {
        let c = body.colour.dims()[1];
        assert_eq!(
            self.config.background.len(),
            c,
            "render: background has {} values for {c} channels",
            self.config.background.len()
        );
        let bg =
            Tensor::<1>::from_floats(self.config.background.as_slice(), &body.colour.device()).reshape([1, c, 1, 1]);
        let (colour, coverage) = match &clothing {
            None => (body.colour.clone(), body.coverage.clone()),
            Some(cl) => {
                let s = sigmoid((body.depth.clone() - cl.depth.clone()) / self.config.depth_falloff_mm);
                let over =
                    |x: &LayerImage, y: &LayerImage| x.colour.clone() + (1.0 - x.coverage.clone()) * y.colour.clone();
                let colour = s.clone() * over(cl, &body) + (1.0 - s) * over(&body, cl);
                let coverage =
                    body.coverage.clone() + cl.coverage.clone() - body.coverage.clone() * cl.coverage.clone();
                (colour, coverage)
            }
        };
        let image = colour + (1.0 - coverage.clone()) * bg;
        let layers = std::iter::once(body).chain(clothing).collect();
        Rendered { image, coverage, layers }
    }

    /// Both layers (or the body alone) drawn and composited (`supersample²` samples per pixel).
    pub fn render(&self, cameras: &[Camera], body: &LayerScene, clothing: Option<&LayerScene>) -> Rendered {
        let n = self.config.supersample.max(1);
        if n == 1 {
            let b = self.render_layer(cameras, body);
            let c = clothing.map(|l| self.render_layer(cameras, l));
            return self.composite(b, c);
        }
        let fine: Vec<Camera> = cameras.iter().map(|c| c.finer(n as u32)).collect();
        let r = Renderer { config: self.config.clone().with_supersample(1) }.render(&fine, body, clothing);
        let layers = r
            .layers
            .into_iter()
            .map(|l| {
                let coverage = box_filter(l.coverage.clone(), n);
                let depth = box_filter(l.depth * l.coverage, n) / coverage.clone().clamp_min(1e-6);
                LayerImage { colour: box_filter(l.colour, n), coverage, depth }
            })
            .collect();
        Rendered { image: box_filter(r.image, n), coverage: box_filter(r.coverage, n), layers }
    }
}

/// Bilinear lookup (module doc, step 3) of `texture: [B, C, T, T]` at `uv: [N, 2]` for fragments
/// of the given samples, with the weights renormalised over the valid texels of `mask`
/// (`[B or 1, 1, T, T]`; 0 where none of the four is valid): `[N, C]`.
pub fn sample_texture(texture: Tensor<4>, mask: Option<Tensor<4>>, uv: Tensor<2>, sample: &[i64]) -> Tensor<2> {
    let device = texture.device();
    let [b, c, t, _] = texture.dims();
    let n = sample.len();
    let masked = mask.is_some();
    let (texture, c) = match mask {
        // The mask rides along as a last channel: premultiplied colour and weight, one gather.
        Some(m) => {
            let m = m.expand([b, 1, t, t]);
            (Tensor::cat(vec![texture * m.clone(), m], 1), c + 1)
        }
        None => (texture, c),
    };
    let flat = texture.permute([0, 2, 3, 1]).reshape([b * t * t, c]);
    let x = uv.clone().narrow(1, 0, 1) * t as f64 - 0.5;
    let y: Tensor<2> = (1.0 - uv.narrow(1, 1, 1)) * t as f64 - 0.5;
    let (x0, y0) = (x.clone().floor().detach(), y.clone().floor().detach());
    let (fx, fy) = (x - x0.clone(), y - y0.clone());
    let base = ints(sample.iter().map(|&s| s * (t * t) as i64).collect(), &device);
    let (x0, y0) = (x0.int().reshape([n]), y0.int().reshape([n]));
    let last = t as i64 - 1;
    let texel = |yy: Tensor<1, Int>, xx: Tensor<1, Int>| {
        let i = base.clone() + yy.clamp(0, last) * t as i64 + xx.clamp(0, last);
        flat.clone().select(0, i)
    };
    let t00 = texel(y0.clone(), x0.clone());
    let t01 = texel(y0.clone(), x0.clone() + 1);
    let t10 = texel(y0.clone() + 1, x0.clone());
    let t11 = texel(y0 + 1, x0 + 1);
    let (gx, gy): (Tensor<2>, Tensor<2>) = (1.0 - fx.clone(), 1.0 - fy.clone());
    let v = t00 * (gx.clone() * gy.clone()) + t01 * (fx.clone() * gy) + t10 * (gx * fy.clone()) + t11 * (fx * fy);
    if masked { v.clone().narrow(1, 0, c - 1) / v.narrow(1, c - 1, 1).clamp_min(1e-6) } else { v }
}
