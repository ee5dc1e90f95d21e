//! End to end through the binary: `demos collect` records a few demonstrations in LeRobot's
//! format, `train --tiny` trains every shipped model on them for a couple of epochs, and
//! `run --controller bc` pours with the trained skill policy, its weights' hashes in the
//! audit trail's run start.

use std::path::Path;
use std::process::{Command, Output};

use quama_engine::records::audit::AuditLog;
use sha2::Digest;

fn quama(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_quama-dose")).args(args).output().unwrap()
}

fn ok(out: &Output, what: &str) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{what} failed ({:?}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn demos_train_and_a_bc_pour_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demos");
    let weights = dir.path().join("weights");
    let (data_s, weights_s) = (data.to_str().unwrap(), weights.to_str().unwrap());

    // Two liquid and two granule pours: enough for an episode-level split of each.
    let collected = ok(
        &quama(&[
            "demos",
            "collect",
            "--quiet",
            "--out",
            data_s,
            "--materials",
            "water,coix",
            "--targets",
            "10",
            "--count",
            "3",
            "--seed",
            "5",
        ]),
        "demos collect",
    );
    assert!(collected.starts_with("6 episodes"), "{collected}");
    assert!(collected.contains("by teleop (seed 5)"), "{collected}");
    let episodes = quama_models::dataset::read_dataset(&data).unwrap();
    assert_eq!(episodes.len(), 6);
    assert_eq!(episodes.iter().filter(|e| e.material == "coix").count(), 3);
    assert!(episodes.iter().all(|e| e.container == "A" && e.target_g == 10.0));
    let seeds: std::collections::HashSet<u64> = episodes.iter().map(|e| e.seed).collect();
    assert_eq!(seeds.len(), 6, "each episode has its own trial seed");

    // The same seed collects the same data.
    let again = dir.path().join("again");
    ok(
        &quama(&[
            "demos",
            "collect",
            "--quiet",
            "--out",
            again.to_str().unwrap(),
            "--materials",
            "water,coix",
            "--targets",
            "10",
            "--count",
            "3",
            "--seed",
            "5",
        ]),
        "demos collect again",
    );
    let read = |p: &Path| quama_models::dataset::read_dataset(p).unwrap();
    assert_eq!(
        quama_models::dataset::dataset_hash(&read(&data)),
        quama_models::dataset::dataset_hash(&read(&again))
    );

    let trained = ok(
        &quama(&[
            "train",
            "--quiet",
            "--tiny",
            "--data",
            data_s,
            "--out",
            weights_s,
            "--max-epochs",
            "2",
            "--validation",
            "0.34",
        ]),
        "train",
    );
    for file in [
        "policy_liquid",
        "policy_granule",
        "policy_liquid_vanilla",
        "policy_granule_vanilla",
        "qpm_delta",
        "qpm_absolute",
    ] {
        let path = weights.join(format!("{file}.safetensors"));
        assert!(trained.contains(&path.display().to_string()), "{file} not reported:\n{trained}");
        let card: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(weights.join(format!("{file}.card.json"))).unwrap(),
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(card["weights_sha256"], hex::encode(sha2::Sha256::digest(&bytes)));
        assert_eq!(card["dataset"]["episodes"].as_u64().unwrap() % 3, 0, "{file}");
        assert!(card["dataset"]["validation_episodes"].as_u64().unwrap() >= 1, "{file}");
        assert!(card["command"].as_str().unwrap().contains("train"), "{file}");
        assert!(card["fit"]["epochs_run"].as_u64().unwrap() <= 2, "{file}");
    }

    // The QPM evaluation reads the weights back and reports finite errors.
    let evaluated = ok(
        &quama(&["train", "--evaluate", "--data", data_s, "--out", weights_s]),
        "train --evaluate",
    );
    assert!(evaluated.contains("| qpm_delta.safetensors | all |"), "{evaluated}");
    assert!(evaluated.contains("| qpm_absolute.safetensors | 10 |"), "{evaluated}");

    // Choosing the kept epoch by pouring: epoch 1 is not judged, epoch 2 is, so epoch 2 is
    // kept whatever the losses say, and the card records its closed-loop score.
    let selected = dir.path().join("selected");
    let select_by_pours = |model: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--quiet",
            "--tiny",
            "--data",
            data_s,
            "--out",
            selected.to_str().unwrap(),
            "--models",
            model,
            "--select-by",
            "pours",
        ];
        args.extend_from_slice(extra);
        quama(&args)
    };
    // The judge pours with the policy it trains, even where the folder's QuaMa
    // configuration names the other variant (the judge's scratch folder holds only the
    // judged variant's policies).
    let config = Path::new(weights_s).join("quama.json");
    std::fs::write(&config, r#"{"policies": {"liquid": "vanilla", "granule": "vanilla"}}"#)
        .unwrap();
    // Two epochs, the second judged on one pour per material and target.
    let second_judged = [
        "--max-epochs",
        "2",
        "--validation",
        "0.34",
        "--select-pours",
        "1",
        "--select-from-epoch",
        "2",
        "--select-with",
        weights_s,
    ];
    let trained = ok(&select_by_pours("policy-liquid", &second_judged), "train --select-by pours");
    assert!(trained.contains("best epoch 2/2"), "{trained}");
    std::fs::remove_file(&config).unwrap();
    // A vanilla policy may be judged under QuaMa instead of BC, it proposing.
    let under_quama = select_by_pours(
        "policy-liquid-vanilla",
        &[&second_judged[..], &["--select-under", "quama"]].concat(),
    );
    ok(&under_quama, "train --select-under quama");
    let stderr = String::from_utf8_lossy(&under_quama.stderr);
    assert!(stderr.contains("policy_liquid_vanilla.safetensors epoch 2: quama MAE"), "{stderr}");
    let card: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(selected.join("policy_liquid.card.json")).unwrap(),
    )
    .unwrap();
    let fit = &card["fit"];
    assert!(fit["history"][0].get("judged_score").is_none(), "{fit}");
    let score = fit["history"][1]["judged_score"].as_f64().unwrap();
    assert!(score.is_finite() && score >= 0.0, "{fit}");
    assert_eq!(fit["best_judged_score"].as_f64(), Some(score));
    assert!(fit["judge_time_s"].as_f64().unwrap() > 0.0);
    let md = std::fs::read_to_string(selected.join("policy_liquid.card.md")).unwrap();
    assert!(md.contains("closed-loop MAE on the tuning pours"), "{md}");
    // Without the models the pours need, a clear error naming the missing file.
    let empty = dir.path().join("no-companions");
    std::fs::create_dir(&empty).unwrap();
    let out = select_by_pours(
        "policy-liquid",
        &["--max-epochs", "1", "--select-with", empty.to_str().unwrap()],
    );
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("policy_granule.safetensors"), "{stderr}");
    assert!(stderr.contains("--select-with"), "{stderr}");

    // A BC pour with those weights; its run start names the policy files and their hashes.
    let recipe = dir.path().join("bc.yaml");
    std::fs::write(&recipe, "recipe: bc smoke\nsteps:\n  - pour 10 g water from A\n").unwrap();
    let audit_dir = dir.path().join("audit");
    let out = quama(&[
        "run",
        "--quiet",
        "--format",
        "json",
        "--controller",
        "bc",
        "--weights",
        weights_s,
        "--audit-dir",
        audit_dir.to_str().unwrap(),
        recipe.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let json: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("no JSON ({e}): {stderr}"));
    let log = AuditLog::read(Path::new(json["audit"].as_str().unwrap())).unwrap();
    let start = log.run_start().unwrap();
    assert_eq!(start.controller.as_ref().unwrap().name, "bc");
    let liquid = weights.join("policy_liquid.safetensors");
    let liquid_hash = hex::encode(sha2::Sha256::digest(std::fs::read(&liquid).unwrap()));
    assert!(
        start
            .model_weights
            .iter()
            .any(|w| w.path.ends_with("policy_liquid.safetensors") && w.sha256 == liquid_hash),
        "{:?}",
        start.model_weights
    );

    // Missing weights: a clear error naming the file.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let out = quama(&[
        "run",
        "--quiet",
        "--controller",
        "bc",
        "--weights",
        empty.to_str().unwrap(),
        "--audit-dir",
        audit_dir.to_str().unwrap(),
        recipe.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("policy_liquid.safetensors"), "{stderr}");
    assert!(stderr.contains("quama-dose train"), "{stderr}");

    // A learned controller's own pours are a dataset too (the QPMs learn what its commands
    // do), and `train --data` takes several folders, trained on together; the QPM's
    // history length is an option its card records.
    let own = dir.path().join("own");
    let collected = ok(
        &quama(&[
            "demos",
            "collect",
            "--quiet",
            "--out",
            own.to_str().unwrap(),
            "--controller",
            "quama",
            "--weights",
            weights_s,
            "--materials",
            "water",
            "--targets",
            "10",
            "--count",
            "2",
            "--seed",
            "6",
        ]),
        "demos collect --controller quama",
    );
    assert!(
        collected.contains("2 episodes") && collected.contains("by quama (seed 6)"),
        "{collected}"
    );
    let both = dir.path().join("both");
    let data_and_own = format!("{data_s},{}", own.display());
    ok(
        &quama(&[
            "train",
            "--quiet",
            "--tiny",
            "--data",
            &data_and_own,
            "--out",
            both.to_str().unwrap(),
            "--models",
            "qpm-delta",
            "--qpm-history",
            "4",
            "--max-epochs",
            "1",
            "--validation",
            "0.25",
        ]),
        "train on two folders",
    );
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(both.join("qpm_delta.card.json")).unwrap())
            .unwrap();
    assert_eq!(card["dataset"]["episodes"].as_u64(), Some(8), "6 + 2 episodes: {card}");
    assert_eq!(card["config"]["history"].as_u64(), Some(4), "{card}");
    let out =
        quama(&["demos", "collect", "--out", own.to_str().unwrap(), "--controller", "nobody"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("nobody") && stderr.contains("quama"), "{stderr}");
}

#[test]
fn noisy_collection_through_the_binary_is_seeded_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let collect = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "demos",
            "collect",
            "--quiet",
            "--materials",
            "water",
            "--targets",
            "10",
            "--count",
            "4",
            "--seed",
            "5",
            "--out",
        ];
        let out_s = out.to_str().unwrap().to_string();
        args.push(&out_s);
        args.extend_from_slice(extra);
        (quama(&args), out)
    };
    let hash = |p: &Path| {
        quama_models::dataset::dataset_hash(&quama_models::dataset::read_dataset(p).unwrap())
    };
    let noise = ["--noise-deg", "1.5", "--noise-clean", "0"];
    let (a, a_dir) = collect("a", &noise);
    ok(&a, "noisy collect");
    let (b, b_dir) = collect("b", &noise);
    ok(&b, "noisy collect again");
    assert_eq!(hash(&a_dir), hash(&b_dir), "the same seed, the same noisy data");
    let (clean, clean_dir) = collect("clean", &[]);
    ok(&clean, "clean collect");
    assert_ne!(hash(&a_dir), hash(&clean_dir), "the noise changed nothing");
    let (bad, _) = collect("bad", &["--noise-deg", "1", "--noise-clean", "2"]);
    assert!(!bad.status.success(), "a clean fraction of 2 was accepted");
    assert!(String::from_utf8_lossy(&bad.stderr).contains("clean fraction"));
}

/// `demos collect` (seed 9, `count` pours a cell) of the `grid` given into `out`, with `extra`.
fn collect_seed_9(
    out: &Path,
    grid: &[&str],
    count: usize,
    extra: &[&str],
) -> (std::process::Output, std::path::PathBuf) {
    let (out_s, count_s) = (out.to_str().unwrap().to_string(), count.to_string());
    let mut args = vec!["demos", "collect", "--quiet", "--seed", "9", "--count", &count_s];
    args.extend_from_slice(grid);
    args.extend_from_slice(&["--out", &out_s]);
    args.extend_from_slice(extra);
    (quama(&args), out.to_path_buf())
}

#[test]
fn a_pace_spread_collection_pours_faster_and_needs_the_demonstrator() {
    let dir = tempfile::tempdir().unwrap();
    let collect = |name: &str, extra: &[&str]| {
        collect_seed_9(
            &dir.path().join(name),
            &["--materials", "water", "--targets", "30"],
            4,
            extra,
        )
    };
    // Each pour's fastest flow over half a second (5 frames), averaged over the pours, g/s.
    let mean_peak_flow = |p: &Path| {
        let episodes = quama_models::dataset::read_dataset(p).unwrap();
        let peak = |e: &quama_models::demo::Episode| {
            e.frames
                .windows(6)
                .map(|w| (w[5].state[6] - w[0].state[6]) / (w[5].timestamp_s - w[0].timestamp_s))
                .fold(0.0f32, f32::max)
        };
        episodes.iter().map(peak).sum::<f32>() / episodes.len() as f32
    };
    let (careful, careful_dir) = collect("careful", &[]);
    ok(&careful, "careful collect");
    let fast_args = ["--teleop-flow", "10,12", "--teleop-tilt-rate", "5,6"];
    let (fast, fast_dir) = collect("fast", &fast_args);
    ok(&fast, "fast collect");
    let (careful_g_per_s, fast_g_per_s) = (mean_peak_flow(&careful_dir), mean_peak_flow(&fast_dir));
    assert!(
        fast_g_per_s > 1.5 * careful_g_per_s,
        "a 10 to 12 g/s demonstrator's peak flow {fast_g_per_s} g/s, the 4 g/s one's {careful_g_per_s}"
    );
    let (pd, _) = collect("pd", &["--controller", "pd", "--teleop-flow", "10"]);
    assert!(!pd.status.success(), "a pace spread was accepted for pd");
    assert!(String::from_utf8_lossy(&pd.stderr).contains("--controller teleop"));
    let (reversed, _) = collect("reversed", &["--teleop-flow", "12,10"]);
    assert!(!reversed.status.success(), "a high-to-low range was accepted");
    assert!(String::from_utf8_lossy(&reversed.stderr).contains("LOW,HIGH"));
}

#[test]
fn a_shaking_collection_moves_coix_along_z_and_needs_the_demonstrator() {
    let dir = tempfile::tempdir().unwrap();
    let collect = |name: &str, extra: &[&str]| {
        collect_seed_9(
            &dir.path().join(name),
            &["--materials", "coix", "--targets", "20"],
            2,
            extra,
        )
    };
    // The widest swing of a state column (0 x, 1 y, 2 z, 3 roll, 4 pitch, 5 yaw) in a pour.
    let swing = |p: &Path, column: usize| {
        let episodes = quama_models::dataset::read_dataset(p).unwrap();
        let range = |e: &quama_models::demo::Episode| {
            let values = e.frames.iter().map(|f| f.state[column]);
            values.clone().fold(f32::MIN, f32::max) - values.fold(f32::MAX, f32::min)
        };
        episodes.iter().map(range).fold(0.0f32, f32::max)
    };
    let (wobbled, wobbled_dir) = collect("wobbled", &[]);
    ok(&wobbled, "wobbled collect");
    let (shaken, shaken_dir) = collect("shaken", &["--teleop-shake"]);
    ok(&shaken, "shaken collect");
    assert!(swing(&wobbled_dir, 4) > 1.0, "the default wobbles in pitch");
    assert!(swing(&wobbled_dir, 2) < 0.5, "the default keeps z: {} mm", swing(&wobbled_dir, 2));
    assert!(swing(&shaken_dir, 2) > 2.0, "shaken along z: {} mm", swing(&shaken_dir, 2));
    assert!(swing(&shaken_dir, 4) < 0.5, "shaken, pitch {} deg", swing(&shaken_dir, 4));
    let (pd, _) = collect("pd", &["--controller", "pd", "--teleop-shake"]);
    assert!(!pd.status.success(), "--teleop-shake was accepted for pd");
    assert!(String::from_utf8_lossy(&pd.stderr).contains("--controller teleop"));
}
