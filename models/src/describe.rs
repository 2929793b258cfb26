//! What `twolayer info --config FILE` prints: each network's parameter count and input / output
//! shapes, computed from the config alone (no weights are allocated, so the paper config's
//! ~10⁸ parameters cost nothing). The tests check these analytic numbers against initialised
//! modules and executed forwards for the `tiny` and `small` configs.

use crate::config::{Layer, ModelConfig};

/// One network's summary; shapes exclude the batch dimension `B`.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkSummary {
    /// The network's name as printed (e.g. "body network").
    pub name: String,
    /// Trainable parameter count.
    pub params: usize,
    /// Named input shapes.
    pub inputs: Vec<(String, Vec<usize>)>,
    /// Named output shapes.
    pub outputs: Vec<(String, Vec<usize>)>,
}

/// A decoder's maps: geometry at `s`, both textures at `t`.
fn maps(s: usize, t: usize) -> Vec<(String, Vec<usize>)> {
    vec![("geometry".into(), vec![3, s, s]), ("texture".into(), vec![3, t, t]), ("residual".into(), vec![3, t, t])]
}

/// Summaries of every network of the config.
pub fn summaries(config: &ModelConfig) -> Vec<NetworkSummary> {
    let (p, f) = (config.pose_dim, config.face_dim);
    let (lc, ls) = (config.latent.channels, config.latent.size);
    let (sb, sc) = (config.uv_size(Layer::Body), config.uv_size(Layer::Clothing));
    let (tb, tc) = (config.texture_size(Layer::Body), config.texture_size(Layer::Clothing));
    let a = config.shadow.ao_size;
    let latent = || vec![lc, ls, ls];
    let mut out = Vec::new();
    let mut body_inputs =
        vec![("pose".to_string(), vec![p]), ("face".into(), vec![f]), ("rays".into(), vec![3, tb, tb])];
    if config.body.use_latent {
        body_inputs.push(("geometry".into(), vec![3, sb, sb]));
        body_inputs.push(("texture".into(), vec![3, tb, tb]));
    }
    out.push(NetworkSummary {
        name: "body network".into(),
        params: config.body_network().num_params(),
        inputs: body_inputs,
        outputs: maps(sb, tb),
    });
    let single = config.is_single_layer();
    let vae = config.clothing_vae();
    // A single-layer model (the baseline) has no clothing networks.
    let clothing = if single {
        vec![]
    } else {
        vec![
            NetworkSummary {
                name: "clothing encoder".into(),
                params: vae.encoder.num_params(),
                inputs: vec![("geometry".into(), vec![3, sc, sc]), ("texture".into(), vec![3, tc, tc])],
                outputs: vec![("mu".into(), latent()), ("logvar".into(), latent())],
            },
            NetworkSummary {
                name: "clothing decoder".into(),
                params: vae.decoder.num_params(),
                inputs: vec![("latent".into(), latent()), ("rays".into(), vec![3, tc, tc])],
                outputs: maps(sc, tc),
            },
        ]
    };
    out.extend(clothing);
    let shadows = [(Layer::Body, "body shadow U-Net", tb), (Layer::Clothing, "clothing shadow U-Net", tc)];
    for (layer, name, s) in shadows.into_iter().take(if single { 1 } else { 2 }) {
        out.push(NetworkSummary {
            name: name.into(),
            params: config.shadow(layer).num_params(),
            inputs: vec![("ao".into(), vec![1, a, a])],
            outputs: vec![("shadow".into(), vec![1, s, s])],
        });
    }
    out.push(NetworkSummary {
        name: "temporal CNN".into(),
        params: config.tcn().num_params(),
        inputs: vec![(format!("poses (L ≤ {})", config.max_window()), vec![config.max_window(), p])],
        outputs: vec![("latent".into(), latent())],
    });
    if single {
        out.push(NetworkSummary {
            name: "single-layer avatar".into(),
            params: config.single_layer_avatar().num_params(),
            inputs: vec![("pose".into(), vec![p]), ("face".into(), vec![f]), ("latent".into(), latent())],
            outputs: vec![("final texture".into(), vec![3, tb, tb])],
        });
        return out;
    }
    out.push(NetworkSummary {
        name: format!("two-layer avatar ({})", if config.grouped { "grouped" } else { "separate" }),
        params: config.avatar().num_params(),
        inputs: vec![("pose".into(), vec![p]), ("face".into(), vec![f])],
        outputs: vec![
            ("body final texture".into(), vec![3, tb, tb]),
            ("clothing final texture".into(), vec![3, tc, tc]),
        ],
    });
    out
}

fn shape(s: &[usize]) -> String {
    let inner: Vec<String> = std::iter::once("B".to_string()).chain(s.iter().map(|d| d.to_string())).collect();
    format!("[{}]", inner.join(", "))
}

fn thousands(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// A human-readable table of [`summaries`] (for `twolayer info --config FILE`).
pub fn describe(config: &ModelConfig) -> String {
    let mut s = String::new();
    let uv = |layer| match (config.uv_size(layer), config.texture_size(layer)) {
        (s, t) if s == t => format!("UV {s}"),
        (s, t) => format!("UV {s} (texture {t})"),
    };
    let layers = if config.is_single_layer() {
        format!("single layer, {}", uv(Layer::Body))
    } else {
        format!("two layers, body {} · clothing {}", uv(Layer::Body), uv(Layer::Clothing))
    };
    s.push_str(&format!(
        "model: {layers} · pose {} · face {} · grid {} · latent {}×{}×{} · AO {} · TCN window ≤ {}\n",
        config.pose_dim,
        config.face_dim,
        config.grid_size,
        config.latent.channels,
        config.latent.size,
        config.latent.size,
        config.shadow.ao_size,
        config.max_window()
    ));
    s.push_str(&format!("{:<28} {:>14}  {}\n", "network", "parameters", "inputs → outputs"));
    for n in summaries(config) {
        let io = |v: &[(String, Vec<usize>)]| {
            v.iter().map(|(k, d)| format!("{k} {}", shape(d))).collect::<Vec<_>>().join(", ")
        };
        s.push_str(&format!("{:<28} {:>14}  {} → {}\n", n.name, thousands(n.params), io(&n.inputs), io(&n.outputs)));
    }
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn thousands_separators() {
        assert_eq!(super::thousands(0), "0");
        assert_eq!(super::thousands(999), "999");
        assert_eq!(super::thousands(1000), "1,000");
        assert_eq!(super::thousands(12345678), "12,345,678");
    }
}
