//! `configs/*.toml`: the three configs parse with the documented values, other tables are
//! ignored, and every kind of invalid value is rejected with an error naming its key.

mod common;

use burn::config::Config;
use common::{PAPER, SMALL, TINY};
use models::config::{Layer, ModelConfig};
use models::error::ConfigError;

fn edit(text: &str, path: &[&str], value: toml::Value) -> String {
    let mut doc: toml::Table = text.parse().unwrap();
    let mut t = &mut doc;
    for k in &path[..path.len() - 1] {
        t = t.get_mut(*k).unwrap().as_table_mut().unwrap();
    }
    t.insert(path[path.len() - 1].to_string(), value);
    toml::to_string(&doc).unwrap()
}

fn remove(text: &str, path: &[&str]) -> String {
    let mut doc: toml::Table = text.parse().unwrap();
    let mut t = &mut doc;
    for k in &path[..path.len() - 1] {
        t = t.get_mut(*k).unwrap().as_table_mut().unwrap();
    }
    t.remove(path[path.len() - 1]);
    toml::to_string(&doc).unwrap()
}

fn err(text: &str) -> ConfigError {
    ModelConfig::from_toml_str(text).expect_err("must be rejected")
}

fn int(v: i64) -> toml::Value {
    toml::Value::Integer(v)
}

fn ints(v: &[i64]) -> toml::Value {
    toml::Value::Array(v.iter().map(|&x| int(x)).collect())
}

#[test]
fn the_three_configs_parse_with_their_values() {
    let p = ModelConfig::from_toml_str(PAPER).unwrap();
    // The pose follows the bundled cmu_mb rig (3 × 30 non-root joints), as in the other configs.
    assert_eq!((p.pose_dim, p.face_dim, p.grid_size), (90, 60, 32));
    assert_eq!((p.latent.channels, p.latent.size), (128, 8));
    assert_eq!(p.tcn.widths, vec![128, 128, 256, 512, 1024, 8192]);
    assert_eq!((p.uv_size(Layer::Body), p.uv_size(Layer::Clothing), p.shadow.ao_size), (1024, 1024, 256));
    assert_eq!(p.body.layer.view_features, 64);
    assert!(!p.body.use_latent && p.grouped);
    let l = &p.loss;
    assert_eq!((l.lambda_geometry, l.lambda_laplacian, l.lambda_texture, l.lambda_kl), (0.5, 50.0, 5.0, 1.0));
    assert_eq!(p.max_window(), 64);
    let s = ModelConfig::from_toml_str(SMALL).unwrap();
    assert_eq!((s.pose_dim, s.grid_size, s.uv_size(Layer::Body)), (90, 16, 64));
    assert_eq!(*s.tcn.widths.last().unwrap(), s.latent.channels * s.latent.size * s.latent.size);
    let t = ModelConfig::from_toml_str(TINY).unwrap();
    assert_eq!((t.pose_dim, t.grid_size, t.uv_size(Layer::Clothing)), (90, 8, 16));
    for c in [&p, &s, &t] {
        assert_eq!(c.loss, p.loss, "every config uses the seed's loss weights");
    }
}

#[test]
fn other_tables_are_ignored() {
    // The shipped files already carry other tables ([train], ...); more of them change nothing.
    let with_more = format!("[capture]\ncameras = 24\n\n{TINY}\n[dataset.uv]\nsize = 64\n");
    assert_eq!(ModelConfig::from_toml_str(&with_more).unwrap(), ModelConfig::from_toml_str(TINY).unwrap());
}

#[test]
fn saved_as_json_and_loaded_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.json");
    let c = ModelConfig::from_toml_str(SMALL).unwrap();
    c.save(&path).unwrap();
    assert_eq!(ModelConfig::load(&path).unwrap(), c);
}

#[test]
fn invalid_values_name_their_key() {
    let cases: Vec<(String, &str, &str)> = vec![
        (edit(TINY, &["model", "body", "uv_size"], int(24)), "model.body.uv_size", "not a power of two"),
        (edit(TINY, &["model", "grid_size"], int(12)), "model.grid_size", "not a power of two"),
        (edit(TINY, &["model", "latent", "size"], int(16)), "model.latent.size", "larger than grid_size"),
        (edit(TINY, &["model", "grid_size"], int(32)), "model.body.uv_size", "not a multiple of grid_size 32"),
        (
            edit(TINY, &["model", "tcn", "widths"], ints(&[16, 16, 32, 32, 64, 100])),
            "model.tcn.widths",
            "must equal the clothing latent's size",
        ),
        (edit(TINY, &["model", "tcn", "widths"], ints(&[])), "model.tcn.widths", "is empty"),
        (edit(TINY, &["model", "loss", "lambda_kl"], toml::Value::Float(0.0)), "model.loss.lambda_kl", "positive"),
        (
            edit(TINY, &["model", "loss", "lambda_texture"], toml::Value::Float(-5.0)),
            "model.loss.lambda_texture",
            "positive",
        ),
        (edit(TINY, &["model", "body", "channels"], ints(&[16, 8, 4])), "model.body.channels", "needs 2 entries"),
        (
            edit(TINY, &["model", "clothing", "encoder_channels"], ints(&[8])),
            "model.clothing.encoder_channels",
            "needs 2 entries",
        ),
        (
            edit(TINY, &["model", "clothing", "channels"], ints(&[16, 16])),
            "model.clothing.channels",
            "grouped = true needs equal",
        ),
        (edit(TINY, &["model", "clothing", "view_size"], int(32)), "model.clothing.view_size", "between grid_size"),
        (edit(TINY, &["model", "shadow", "channels"], ints(&[4, 0])), "model.shadow.channels", "entry 1 is 0"),
        (
            edit(TINY, &["model", "masks", "cell_threshold"], toml::Value::Float(1.5)),
            "model.masks.cell_threshold",
            "[0, 1)",
        ),
        (edit(TINY, &["model", "body", "noise_std"], toml::Value::Float(-1.0)), "model.body.noise_std", "non-negative"),
        (edit(TINY, &["model", "tcn", "kernel_size"], int(4)), "model.tcn.kernel_size", "odd"),
        (
            edit(TINY, &["model", "body", "geometry_unit_mm"], toml::Value::Float(0.0)),
            "model.body.geometry_unit_mm",
            "positive",
        ),
        (edit(TINY, &["model", "body", "uv_sise"], int(16)), "model.body.uv_sise", "unknown field"),
        (
            edit(TINY, &["model", "body", "texture_size"], int(48)),
            "model.body.texture_size",
            "not uv_size 16 × a power of two",
        ),
        (
            edit(TINY, &["model", "body", "texture_size"], int(8)),
            "model.body.texture_size",
            "not uv_size 16 × a power of two",
        ),
        (
            edit(TINY, &["model", "body", "texture_size"], int(32)),
            "model.body.texture_channels",
            "needs 1 entries (log2(texture_size 32 / uv_size 16))",
        ),
        (
            edit(
                &edit(TINY, &["model", "body", "texture_size"], int(32)),
                &["model", "body", "texture_channels"],
                ints(&[4]),
            ),
            "model.body.view_channels",
            "needs 3 entries (log2(texture_size 32 / view_size 8) + 1)",
        ),
        (
            edit(
                &edit(
                    &edit(TINY, &["model", "body", "texture_size"], int(32)),
                    &["model", "body", "texture_channels"],
                    ints(&[4]),
                ),
                &["model", "body", "view_channels"],
                ints(&[8, 4, 4]),
            ),
            "model.clothing.texture_size",
            "grouped = true needs equal",
        ),
        (
            edit(TINY, &["model", "clothing", "use_latent"], toml::Value::Boolean(true)),
            "model.clothing.use_latent",
            "unknown field",
        ),
        (edit(TINY, &["model", "loss", "lambda_kll"], int(1)), "model.loss.lambda_kll", "unknown field"),
        (edit(TINY, &["model", "grid_sise"], int(16)), "model.grid_sise", "unknown key"),
        (
            edit(TINY, &["model", "body", "uv_size"], toml::Value::String("big".into())),
            "model.body.uv_size",
            "invalid type",
        ),
        (remove(TINY, &["model", "shadow", "ao_size"]), "model.shadow.ao_size", "missing field `ao_size`"),
        (remove(TINY, &["model", "seed"]), "model.seed", "missing key"),
        (remove(TINY, &["model"]), "model", "missing table"),
    ];
    for (text, key, words) in cases {
        let e = err(&text);
        assert_eq!(e.key(), Some(key), "{e}");
        assert!(e.to_string().contains(words), "`{e}` should say `{words}`");
        println!("{e}");
    }
    // Non-grouped configs may give the layers different trunks.
    let ok = edit(
        &edit(TINY, &["model", "grouped"], toml::Value::Boolean(false)),
        &["model", "clothing", "channels"],
        ints(&[16, 16]),
    );
    ModelConfig::from_toml_str(&ok).unwrap();
    assert!(matches!(err("[model\nx = 1"), ConfigError::Parse(_)));
}
