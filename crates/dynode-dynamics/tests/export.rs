//! Exported models (feature `export`): what `export` writes, `ExportedModel::load` reads back
//! into a model that predicts bit for bit like the trained one, for every model kind; damaged,
//! mixed or foreign files are clear errors naming the file, never a panic or a wrong model.
#![cfg(feature = "export")]

use std::path::Path;

use dynode_dynamics::export::{
    DESCRIPTION_FILE, ExportError, ExportedModel, Names, WEIGHTS_FILE, export,
};
use dynode_dynamics::{Dataset, DynamicsModel, ModelConfig, Rollout, build_model};

/// A fresh, empty scratch directory of this test, removed when the returned value is dropped.
fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("dynode-export-{name}-"))
        .tempdir()
        .expect("a scratch directory under the system temp dir")
}

/// A model of `config` trained a few steps on a damped oscillator with a force input.
fn trained(config: &ModelConfig) -> Box<dyn DynamicsModel> {
    let mut data = Dataset::new(2, 1);
    for e in 0..4 {
        let (mut x, mut v) = (0.3 * e as f64 - 0.5, 0.0);
        let (mut obs, mut actions) = (vec![x, v], Vec::new());
        for t in 0..30 {
            let u = (0.4 * t as f64 + e as f64).sin();
            for _ in 0..10 {
                let a = -x - 0.2 * v + u;
                v += 0.01 * a;
                x += 0.01 * v;
            }
            obs.extend([x, v]);
            actions.push(u);
        }
        data.push(Rollout {
            observations: obs,
            actions,
            rewards: vec![0.0; 30],
        })
        .unwrap();
    }
    let mut model = build_model(config, 2, 1, 0.1).unwrap();
    model.fit_normalizer(&data).unwrap();
    for _ in 0..5 {
        model.train_step(&data).unwrap();
    }
    model
}

fn write(dir: &Path, model: &dyn DynamicsModel) {
    let names = Names {
        state: vec!["x".into(), "v".into()],
        action: vec!["u".into()],
        time: None,
    };
    let files = export(model, &names).unwrap();
    std::fs::write(dir.join(WEIGHTS_FILE), &files.weights).unwrap();
    std::fs::write(dir.join(DESCRIPTION_FILE), &files.description).unwrap();
}

fn small(mut config: ModelConfig) -> ModelConfig {
    config.hidden = vec![16, 16];
    config
}

#[test]
fn a_loaded_export_predicts_the_bits_of_the_trained_model() {
    for (name, config) in [
        ("nn", small(ModelConfig::nn())),
        ("euler", small(ModelConfig::dynode_euler())),
        ("rk4", small(ModelConfig::dynode_rk4())),
    ] {
        let dir = scratch(name);
        let dir = dir.path();
        let model = trained(&config);
        write(dir, model.as_ref());
        let loaded = ExportedModel::load(dir).unwrap();
        assert_eq!(loaded.description.state, ["x", "v"]);
        assert_eq!(loaded.description.obs_dim, 2);
        let (start, actions) = ([0.2, -0.1], [0.5, -0.3, 0.9, 0.0]);
        let want = model.rollout(&start, &actions, 1).unwrap();
        let got = loaded.rollout(&start, &actions, 1).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&want), "{name}");
        // The same model always exports the same bytes.
        assert_eq!(
            export(loaded.model(), &names_of(&loaded)).unwrap().weights,
            std::fs::read(dir.join(WEIGHTS_FILE)).unwrap(),
            "{name}"
        );
    }
}

fn names_of(m: &ExportedModel) -> Names {
    Names {
        state: m.description.state.clone(),
        action: m.description.action.clone(),
        time: m.description.time.clone(),
    }
}

#[test]
fn damaged_mixed_or_missing_files_are_errors_naming_the_file() {
    let dir = scratch("bad");
    let dir = dir.path();
    let nn = trained(&small(ModelConfig::nn()));
    write(dir, nn.as_ref());

    // A flipped byte in the weights: the checksum catches it.
    let weights = dir.join(WEIGHTS_FILE);
    let good = std::fs::read(&weights).unwrap();
    let mut bad = good.clone();
    let last = bad.len() - 1;
    bad[last] ^= 1;
    std::fs::write(&weights, &bad).unwrap();
    let e = ExportedModel::load(dir).err().unwrap();
    assert!(matches!(e, ExportError::Checksum { .. }), "{e}");
    assert!(e.to_string().contains("model.safetensors"), "{e}");

    // Another model's weights with their own checksum in this description: shapes differ.
    let other = trained(&ModelConfig {
        hidden: vec![8],
        ..ModelConfig::nn()
    });
    let other_files = export(other.as_ref(), &Names::default()).unwrap();
    std::fs::write(&weights, &other_files.weights).unwrap();
    let desc_path = dir.join(DESCRIPTION_FILE);
    let desc = String::from_utf8(std::fs::read(&desc_path).unwrap()).unwrap();
    let sha = |b: &[u8]| dynode_dynamics::export::sha256_hex(b);
    std::fs::write(
        &desc_path,
        desc.replace(&sha(&good), &sha(&other_files.weights)),
    )
    .unwrap();
    let e = ExportedModel::load(dir).err().unwrap();
    assert!(matches!(e, ExportError::Weights { .. }), "{e}");

    // Not safetensors at all, with a matching checksum.
    std::fs::write(&weights, b"not a tensor file").unwrap();
    std::fs::write(
        &desc_path,
        desc.replace(&sha(&good), &sha(b"not a tensor file")),
    )
    .unwrap();
    let e = ExportedModel::load(dir).err().unwrap();
    assert!(e.to_string().contains("safetensors"), "{e}");

    // A newer format version, and a description that is not JSON.
    std::fs::write(&weights, &good).unwrap();
    std::fs::write(
        &desc_path,
        desc.replace("\"version\": 1", "\"version\": 99"),
    )
    .unwrap();
    let e = ExportedModel::load(dir).err().unwrap();
    assert!(e.to_string().contains("version 99"), "{e}");
    std::fs::write(&desc_path, "{").unwrap();
    let e = ExportedModel::load(dir).err().unwrap();
    assert!(matches!(e, ExportError::Description { .. }), "{e}");
    assert!(e.to_string().contains("model.json"), "{e}");

    // Weights whose normaliser was edited (obs_std 0), with a matching checksum: refused as
    // corrupt, naming the array, instead of a model that predicts NaN.
    let mut arrays = dynode_autodiff::safetensors::decode(&good).unwrap();
    let std = arrays
        .iter_mut()
        .find(|a| a.name == "normalizer.obs_std")
        .unwrap();
    let dynode_autodiff::ArrayData::F64(v) = &mut std.data else {
        panic!("obs_std is not F64")
    };
    v[0] = 0.0;
    let edited = dynode_autodiff::safetensors::encode(&arrays).unwrap();
    std::fs::write(&weights, &edited).unwrap();
    std::fs::write(&desc_path, desc.replace(&sha(&good), &sha(&edited))).unwrap();
    let e = ExportedModel::load(dir).err().unwrap();
    assert!(matches!(e, ExportError::Corrupt { .. }), "{e}");
    let e = e.to_string();
    let want = format!(
        "{} is corrupt: normalizer.obs_std[0] is 0.0: a std must be finite",
        weights.display()
    );
    assert!(e.starts_with(&want), "{e}");
    std::fs::write(&weights, &good).unwrap();
    std::fs::write(&desc_path, &desc).unwrap();
    ExportedModel::load(dir).unwrap();

    // No export there.
    std::fs::remove_file(&desc_path).unwrap();
    let e = ExportedModel::load(dir).err().unwrap();
    assert!(matches!(e, ExportError::Read { .. }), "{e}");
}
