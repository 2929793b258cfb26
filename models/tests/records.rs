//! A record saved (burnpack, to a temporary directory) and loaded into a freshly initialised
//! network — different seed, so different weights — reproduces the outputs bit for bit. The
//! masks and geometry constants are rebuilt at init, not stored.

mod common;

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Device;
use common::{SMALL, TINY, avatar_input, config, masks, randn, values};
use models::rng::Rng;

#[test]
fn avatar_record_round_trips_bit_for_bit() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in [("tiny", TINY), ("small", SMALL)] {
        let c = config(text);
        let m = masks(&c);
        let avatar = c.avatar().init(&m, &device).unwrap();
        let input = avatar_input(&c, 2, 41, &device);
        let before = avatar.forward(input.clone(), None);
        let path = dir.path().join(format!("avatar-{name}"));
        avatar.clone().into_record().save(&path).unwrap();
        let mut other = c.clone();
        other.seed = 12345;
        let fresh = other.avatar().init(&m, &device).unwrap();
        let differs =
            values(fresh.forward(input.clone(), None).body.final_texture) != values(before.body.final_texture.clone());
        assert!(differs, "another seed must give other outputs, or the test proves nothing");
        let record = ModuleRecord::load(&path).unwrap();
        let loaded = fresh.load_record(record);
        let after = loaded.forward(input, None);
        for (a, b, what) in [
            (&before.body.decoded.geometry, &after.body.decoded.geometry, "body geometry"),
            (&before.body.final_texture, &after.body.final_texture, "body texture"),
            (&before.clothing.decoded.geometry, &after.clothing.decoded.geometry, "clothing geometry"),
            (&before.clothing.final_texture, &after.clothing.final_texture, "clothing texture"),
            (&before.clothing.shadow, &after.clothing.shadow, "clothing shadow"),
        ] {
            let (a, b) = (values(a.clone()), values(b.clone()));
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "{name}: {what} differs after reload");
        }
        let size = std::fs::metadata(path.with_extension("bpk")).map(|m| m.len()).unwrap_or(0);
        println!(
            "{name}: {} parameters, record {size} bytes, reloaded outputs identical bit for bit",
            loaded.num_params()
        );
    }
}

#[test]
fn tcn_record_round_trips_bit_for_bit() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let c = config(TINY);
    let tcn = c.tcn().init(&device);
    let mut rng = Rng::new(5);
    let x = randn([3, 30, c.pose_dim], 0.3, &mut rng, &device);
    let before = values(tcn.forward(x.clone()));
    let path = dir.path().join("tcn");
    tcn.into_record().save(&path).unwrap();
    let mut other = c.clone();
    other.seed = 77;
    let loaded = other.tcn().init(&device).load_record(ModuleRecord::load(&path).unwrap());
    let after = values(loaded.forward(x));
    assert!(before.iter().zip(&after).all(|(a, b)| a.to_bits() == b.to_bits()));
}
