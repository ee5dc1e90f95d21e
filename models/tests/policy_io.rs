//! Weight files and model cards: bit-exact round trips, loads from the file alone, and
//! the checks that refuse the wrong file.

mod policy_support;

use candle_core::{Device, Tensor};
use candle_nn::{Init, VarMap};
use quama_models::dataset::dataset_hash;
use quama_models::policy::{train_policy, PolicyConfig, PolicyError, PolicyHead, SkillPolicy};
use quama_models::train::{
    card_paths, load_into_varmap, read_weights, save_weights, seeded_var_builder, FitConfig,
    ModelCard, TrainError, WeightsMeta,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn bits(varmap: &VarMap) -> Vec<(String, Vec<u32>)> {
    let data = varmap.data().lock().unwrap();
    let mut all: Vec<(String, Vec<u32>)> = data
        .iter()
        .map(|(name, var)| {
            let v = var.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            (name.clone(), v.into_iter().map(f32::to_bits).collect())
        })
        .collect();
    all.sort();
    all
}

fn quick(
    head: PolicyHead,
) -> (quama_models::policy::TrainedPolicy, Vec<quama_models::demo::Episode>) {
    let episodes = policy_support::pour_episodes(4, 8);
    let cfg = PolicyConfig {
        head,
        d_model: 16,
        heads: 2,
        layers: 1,
        ffn_mult: 2,
        ..PolicyConfig::default()
    };
    let fit = FitConfig { max_epochs: 2, batch_size: 128, seed: 42, ..FitConfig::default() };
    let trained =
        train_policy(&episodes, cfg, &fit, 0.25, "quama-dose train policy demos.jsonl", |_| {})
            .unwrap();
    (trained, episodes)
}

#[test]
fn weights_round_trip_bit_exactly_and_load_from_the_file_alone() {
    let dir = tempfile::tempdir().unwrap();
    for head in [PolicyHead::Act, PolicyHead::Diffusion] {
        let (trained, episodes) = quick(head);
        let path = dir.path().join(format!("{head:?}.safetensors"));
        let card = trained.save(&path).unwrap();
        let (loaded, varmap) = SkillPolicy::load(&path, &Device::Cpu).unwrap();
        assert_eq!(bits(&varmap), bits(&trained.varmap));
        assert_eq!(loaded.config(), trained.policy.config());
        assert_eq!(loaded.normalisation(), trained.policy.normalisation());
        let obs = quama_models::policy::PolicySample::from_episode(&episodes[0], loaded.config())
            .unwrap()[20]
            .observation
            .clone();
        let a = trained.policy.propose(&obs, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let b = loaded.propose(&obs, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        assert_eq!(a, b);

        // The card beside the weights describes them.
        let (json, md) = card_paths(&path);
        let read = ModelCard::read_beside(&path).unwrap();
        assert_eq!(
            (
                &read.weights_sha256,
                &read.config,
                &read.normalisation,
                &read.dataset,
                &read.fit.history
            ),
            (
                &card.weights_sha256,
                &card.config,
                &card.normalisation,
                &card.dataset,
                &card.fit.history
            )
        );
        card.verify_weights(&path).unwrap();
        assert_eq!(card.dataset.sha256, dataset_hash(&episodes));
        assert_eq!(card.dataset.episodes, 4);
        assert_eq!(card.dataset.train_episodes + card.dataset.validation_episodes, 4);
        assert_eq!(card.seed, 42);
        assert!(card.parameters > 1000);
        assert_eq!(card.fit.epochs_run, 2);
        assert!(card.fit.best_validation_loss.is_some());
        assert!(json.exists());
        let roll = card.metrics["roll_mae_deg"].as_f64().unwrap();
        assert!(roll.is_finite() && roll > 0.0, "{roll}");
        assert_eq!(
            card.metrics["samples"].as_u64().unwrap() as usize,
            card.dataset.validation_samples
        );
        let page = std::fs::read_to_string(&md).unwrap();
        assert!(page.contains(&card.weights_sha256) && page.contains("quama-dose train policy"));
        assert!(page.contains("roll mae deg"), "{page}");

        // A changed byte is caught by the card.
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&path, bytes).unwrap();
        assert!(matches!(card.verify_weights(&path), Err(TrainError::CardMismatch { .. })));
    }
}

#[test]
fn the_dataset_hash_follows_the_content() {
    let episodes = policy_support::pour_episodes(3, 1);
    let same = episodes.clone();
    assert_eq!(dataset_hash(&episodes), dataset_hash(&same));
    let mut changed = episodes.clone();
    changed[1].frames[7].action[3] += 1e-3;
    assert_ne!(dataset_hash(&episodes), dataset_hash(&changed));
    let mut swapped = episodes.clone();
    swapped.swap(0, 1);
    assert_ne!(dataset_hash(&episodes), dataset_hash(&swapped));
    assert_eq!(dataset_hash(&episodes).len(), 64);
}

#[test]
fn wrong_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let varmap = VarMap::new();
    let vb = seeded_var_builder(&varmap, 1, &Device::Cpu);
    vb.get_with_hints((2, 3), "a", Init::Const(0.5)).unwrap();
    let meta = WeightsMeta {
        kind: "qpm".into(),
        config: serde_json::json!({"h": 10}),
        normalisation: serde_json::json!(null),
    };
    let path = dir.path().join("qpm.safetensors");
    save_weights(&varmap, &meta, &path).unwrap();
    let (read_meta, tensors) = read_weights(&path, &Device::Cpu).unwrap();
    assert_eq!(read_meta, meta);
    // Not a policy.
    assert!(matches!(
        SkillPolicy::load(&path, &Device::Cpu),
        Err(PolicyError::Train(TrainError::KindMismatch { .. }))
    ));
    // A model with one more variable than the file.
    let bigger = VarMap::new();
    let vb = seeded_var_builder(&bigger, 1, &Device::Cpu);
    vb.get_with_hints((2, 3), "a", Init::Const(0.0)).unwrap();
    vb.get_with_hints(4, "b", Init::Const(0.0)).unwrap();
    assert!(
        matches!(load_into_varmap(&bigger, tensors.clone()), Err(TrainError::MissingTensor(n)) if n == "b")
    );
    // A model whose variable has another shape.
    let other = VarMap::new();
    seeded_var_builder(&other, 1, &Device::Cpu)
        .get_with_hints((3, 2), "a", Init::Const(0.0))
        .unwrap();
    assert!(matches!(
        load_into_varmap(&other, tensors.clone()),
        Err(TrainError::ShapeMismatch { .. })
    ));
    // A file with a tensor the model lacks.
    let mut extra = tensors;
    extra.insert("zz".into(), Tensor::zeros(1, candle_core::DType::F32, &Device::Cpu).unwrap());
    let same = VarMap::new();
    seeded_var_builder(&same, 1, &Device::Cpu)
        .get_with_hints((2, 3), "a", Init::Const(0.0))
        .unwrap();
    assert!(
        matches!(load_into_varmap(&same, extra), Err(TrainError::UnexpectedTensor(n)) if n == "zz")
    );
    // Not a weight file at all.
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not safetensors").unwrap();
    assert!(SkillPolicy::load(&junk, &Device::Cpu).is_err());
}
