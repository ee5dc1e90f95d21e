//! MPAR: the tree search against the naive batch, tie-breaking and configuration.

mod qpm_support;

use candle_core::{Device, Tensor};
use qpm_support::{new_model, randomize, synthetic_episodes, train, windows, SynthEpisode};
use quama_models::mpar::{ActionDimension, MparConfig, MparQuery, NaiveMpar, Refinement, TreeMpar};
use quama_models::qpm::{
    Activation, Qpm, QpmConfig, QpmHistory, QpmSample, QpmVariant, QpmWeights,
};

/// Predictions of the two implementations may differ by float rounding only.
const TOL_G: f32 = 1e-4;

/// The history and the demonstrated next K actions (as a policy's proposal) at frame t.
fn query_parts(e: &SynthEpisode, t: usize, cfg: &QpmConfig) -> (QpmHistory, Vec<[f32; 6]>) {
    let previous: Vec<[f32; 6]> = (0..=t).map(|s| e.actions[s.max(1) - 1]).collect();
    let history = QpmHistory::from_recent(&e.quantities_g[..=t], &previous, cfg.history).unwrap();
    let proposal = e.actions[t..t + cfg.horizon].to_vec();
    (history, proposal)
}

/// Runs both and checks they agree; returns the tree's refinement.
fn compare(qpm: &Qpm, mpar: &MparConfig, query: &MparQuery, label: &str) -> Refinement {
    let naive = NaiveMpar::new(qpm.clone(), mpar.clone(), Device::Cpu).unwrap();
    let mut tree = TreeMpar::new(&qpm.export_weights().unwrap(), mpar.clone()).unwrap();
    let k = mpar.horizon;
    let all = naive.predict_all(query).unwrap();
    let by_naive = naive.refine_from_predictions(query, &all).unwrap();
    let by_tree = tree.refine(query).unwrap();
    let naive_finals: Vec<f32> = all.chunks_exact(k).map(|r| r[k - 1]).collect();
    let tree_finals = tree.leaf_finals_g();
    assert_eq!(tree_finals.len(), naive_finals.len(), "{label}");
    let worst =
        naive_finals.iter().zip(tree_finals).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(worst <= TOL_G, "{label}: leaf predictions differ by {worst} g");
    let spread = naive_finals.iter().fold(f32::MIN, |a, &b| a.max(b))
        - naive_finals.iter().fold(f32::MAX, |a, &b| a.min(b));
    // Beyond rounding, so that the argmin means something (a model trained for a few
    // steps can predict a near-target window's candidates within a milligram).
    assert!(spread > 2.0 * TOL_G, "{label}: candidates must differ ({spread} g)");

    // Same argmin. Only when another candidate is within rounding of the best (or of the
    // tie band's edge) may the two pick differently, and then the tree's pick must be as
    // good up to rounding and the band.
    let err = |q: f32| (q - query.target_g).abs();
    if by_tree.candidate != by_naive.candidate {
        let gap =
            (err(naive_finals[by_tree.candidate]) - err(naive_finals[by_naive.candidate])).abs();
        assert!(
            gap <= 2.0 * TOL_G + mpar.tie_band_g,
            "{label}: tree picked {} naive {} (gap {gap} g)",
            by_tree.candidate,
            by_naive.candidate
        );
        eprintln!(
            "{label}: near tie ({gap} g) between {} and {}",
            by_tree.candidate, by_naive.candidate
        );
    } else {
        assert_eq!(by_tree.action, by_naive.action, "{label}");
        assert_eq!(by_tree.deltas, by_naive.deltas, "{label}");
        for (a, b) in by_tree.predicted_path_g.iter().zip(&by_naive.predicted_path_g) {
            assert!((a - b).abs() <= TOL_G, "{label}: path {a} vs {b}");
        }
    }
    assert_eq!(by_tree.predicted_path_g.len(), k);
    assert_eq!(by_tree.predicted_final_g, by_tree.predicted_path_g[k - 1]);
    assert_eq!(by_tree.predicted_final_g, tree_finals[by_tree.candidate]);
    let best = tree_finals.iter().map(|&q| err(q)).fold(f32::MAX, f32::min);
    let chosen = err(by_tree.predicted_final_g);
    if by_tree.candidate == mpar.unrefined_candidate().unwrap_or(usize::MAX) {
        assert!(chosen <= best + mpar.tie_band_g + TOL_G, "{label}: unrefined outside the band");
    } else {
        assert_eq!(chosen, best, "{label}: not the argmin");
    }
    let (a, b) = (by_tree.unrefined_final_g, by_naive.unrefined_final_g);
    if let (Some(a), Some(b)) = (a, b) {
        assert!((a - b).abs() <= TOL_G);
    }
    by_tree
}

fn model_cfg(
    d_model: usize,
    heads: usize,
    layers: usize,
    activation: Activation,
    variant: QpmVariant,
) -> QpmConfig {
    QpmConfig {
        d_model,
        heads,
        layers,
        activation,
        variant,
        ffn_multiplier: 4,
        ..QpmConfig::default()
    }
}

/// MPAR over fewer steps (the QPM's causal mask makes that the same search on a prefix):
/// the naive batch runs unoptimised in `cargo test`, about 30 s for all 6561 candidates, so
/// only some cases take the full default search.
fn steps(horizon: usize) -> MparConfig {
    MparConfig { horizon, ..MparConfig::default() }
}

#[test]
fn mpar_tree_matches_naive_on_random_models_and_varied_histories() {
    let episodes = synthetic_episodes(3, 21);
    let four_deltas = MparConfig {
        deltas: vec![-1.0, -0.25, 0.0, 0.75],
        horizon: 4,
        dimension: ActionDimension::Pitch,
        threads: 2,
        tie_band_g: 0.0,
    };
    let one_thread = MparConfig { threads: 1, ..steps(6) };
    let shipped = QpmConfig::default();
    let cases = [
        // The shipped model and search in full, mid-pour.
        (shipped.clone(), MparConfig::default(), vec![(1, 25)], 1),
        // Start of a pour (padded history), mid-pour, and past the turn.
        (shipped, steps(6), vec![(0, 2), (2, 50)], 1),
        (
            model_cfg(16, 2, 2, Activation::Gelu, QpmVariant::Delta),
            steps(5),
            vec![(0, 2), (1, 25), (2, 50)],
            2,
        ),
        (
            model_cfg(16, 4, 2, Activation::Silu, QpmVariant::Absolute),
            four_deltas,
            vec![(0, 2), (1, 25), (2, 50)],
            3,
        ),
        // Three heads take the generic per-head loops.
        (
            model_cfg(24, 3, 1, Activation::Relu, QpmVariant::Delta),
            one_thread,
            vec![(1, 25), (2, 50)],
            4,
        ),
    ];
    for (cfg, mpar, at, seed) in cases {
        let samples = windows(&episodes, &cfg);
        let (qpm, varmap) = new_model(&cfg, &samples);
        randomize(&varmap, seed);
        for (e, t) in at {
            let (history, proposal) = query_parts(&episodes[e], t, &cfg);
            for target_g in [episodes[e].target_g, history.q_now_g + 0.3] {
                let query = MparQuery { history: &history, proposal: &proposal, target_g };
                let label = format!("{cfg:?} {mpar:?} e{e} t{t} q*{target_g}");
                compare(&qpm, &mpar, &query, &label);
            }
        }
    }
}

#[test]
fn mpar_tree_matches_naive_on_briefly_trained_models() {
    let episodes = synthetic_episodes(8, 31);
    for (cfg, mpar, at, seed) in [
        (QpmConfig::default(), MparConfig::default(), vec![(4, 30)], 5),
        (QpmConfig::default(), steps(5), vec![(3, 10), (5, 45)], 5),
        (
            model_cfg(16, 2, 2, Activation::Relu, QpmVariant::Absolute),
            steps(5),
            vec![(3, 10), (4, 30)],
            6,
        ),
    ] {
        let samples = windows(&episodes, &cfg);
        let (qpm, varmap) = new_model(&cfg, &samples);
        let (before, after) = train(&qpm, &varmap, &samples, 40, 32, 3e-3, seed);
        assert!(after < before, "training moved the loss {before} -> {after}");
        for (e, t) in at {
            let (history, proposal) = query_parts(&episodes[e], t, &cfg);
            let query = MparQuery {
                history: &history,
                proposal: &proposal,
                target_g: episodes[e].target_g,
            };
            let label = format!("trained {:?} {mpar:?} e{e} t{t}", cfg.variant);
            compare(&qpm, &mpar, &query, &label);
        }
    }
}

#[test]
fn mpar_ties_keep_the_unrefined_proposal() {
    // A model blind to roll predicts the same for every candidate: the search must then
    // leave the policy's action alone.
    let cfg = model_cfg(16, 2, 1, Activation::Relu, QpmVariant::Delta);
    let episodes = synthetic_episodes(2, 41);
    let samples = windows(&episodes, &cfg);
    let (qpm, mut varmap) = new_model(&cfg, &samples);
    randomize(&varmap, 42);
    let w =
        varmap.data().lock().unwrap()["future_embed.weight"].as_tensor().to_vec2::<f32>().unwrap();
    let blind: Vec<f32> = w
        .iter()
        .flat_map(|row| row.iter().enumerate().map(|(j, &v)| if j == 3 { 0.0 } else { v }))
        .collect();
    let blind = Tensor::from_vec(blind, (cfg.d_model, 6), &Device::Cpu).unwrap();
    varmap.set_one("future_embed.weight", blind).unwrap();
    let (history, proposal) = query_parts(&episodes[0], 20, &cfg);
    let mpar = MparConfig { horizon: 4, ..MparConfig::default() };
    let query = MparQuery { history: &history, proposal: &proposal, target_g: 100.0 };
    let naive = NaiveMpar::new(qpm.clone(), mpar.clone(), Device::Cpu).unwrap();
    let mut tree = TreeMpar::new(&qpm.export_weights().unwrap(), mpar.clone()).unwrap();
    let unrefined = mpar.unrefined_candidate().unwrap();
    assert_eq!(unrefined, 40); // digits 1111 in base 3
    for r in [naive.refine(&query).unwrap(), tree.refine(&query).unwrap()] {
        assert_eq!(r.candidate, unrefined);
        assert_eq!(r.deltas, vec![0.0; 4]);
        assert_eq!(r.action, proposal[0]);
        assert_eq!(r.unrefined_final_g, Some(r.predicted_final_g));
        assert_eq!(r.candidates, 81);
    }
}

/// A randomised QPM of the shipped shape and a mid-pour query from a synthetic episode
/// (seed `seed`, the weights `seed + 1`).
fn random_shipped_query(seed: u64) -> (QpmWeights, QpmHistory, Vec<[f32; 6]>) {
    let cfg = QpmConfig::default();
    let episodes = synthetic_episodes(1, seed);
    let samples = windows(&episodes, &cfg);
    let (qpm, varmap) = new_model(&cfg, &samples);
    randomize(&varmap, seed + 1);
    let (history, proposal) = query_parts(&episodes[0], 30, &cfg);
    (qpm.export_weights().unwrap(), history, proposal)
}

#[test]
fn mpar_keeps_the_proposal_within_the_tie_band_and_leaves_it_beyond() {
    let (weights, history, proposal) = random_shipped_query(61);
    let exact = MparConfig { tie_band_g: 0.0, ..MparConfig::default() };
    let mut tree = TreeMpar::new(&weights, exact.clone()).unwrap();
    let unrefined = exact.unrefined_candidate().unwrap();
    let target_g = 1e4;
    let best =
        tree.refine(&MparQuery { history: &history, proposal: &proposal, target_g }).unwrap();
    let gap_g = (best.predicted_final_g - best.unrefined_final_g.unwrap()).abs();
    assert!(best.candidate != unrefined && gap_g > 1e-4, "the search must find a better one");
    for (band_g, keeps) in [(0.5 * gap_g, false), (2.0 * gap_g, true)] {
        let mpar = MparConfig { tie_band_g: band_g, ..exact.clone() };
        let mut tree = TreeMpar::new(&weights, mpar).unwrap();
        let r =
            tree.refine(&MparQuery { history: &history, proposal: &proposal, target_g }).unwrap();
        assert_eq!(r.candidate == unrefined, keeps, "band {band_g} g, gap {gap_g} g");
    }
}

#[test]
fn mpar_refined_action_is_the_proposal_plus_the_first_delta() {
    let (weights, history, proposal) = random_shipped_query(51);
    // Exact ties only: the extremes may lie within the tie band of the proposal.
    let mpar = MparConfig { tie_band_g: 0.0, ..MparConfig::default() };
    let mut tree = TreeMpar::new(&weights, mpar.clone()).unwrap();
    // Ask for the largest and the smallest predicted outcome in turn.
    for target_g in [1e4, -1e4] {
        let r =
            tree.refine(&MparQuery { history: &history, proposal: &proposal, target_g }).unwrap();
        let finals = tree.leaf_finals_g();
        let extreme = if target_g > 0.0 {
            finals.iter().cloned().fold(f32::MIN, f32::max)
        } else {
            finals.iter().cloned().fold(f32::MAX, f32::min)
        };
        assert_eq!(r.predicted_final_g, extreme);
        let mut expect = proposal[0];
        expect[3] += r.deltas[0];
        assert_eq!(r.action, expect);
        // Candidate numbering: step 0 is the most significant base-3 digit.
        let digits: Vec<usize> = (0..8).rev().map(|p| (r.candidate / 3usize.pow(p)) % 3).collect();
        let deltas: Vec<f32> = digits.iter().map(|&i| mpar.deltas[i]).collect();
        assert_eq!(r.deltas, deltas);
    }
}

#[test]
fn mpar_rejects_bad_configs_and_queries() {
    let cfg = QpmConfig::default();
    let episodes = synthetic_episodes(1, 61);
    let samples = windows(&episodes, &cfg);
    let (qpm, _varmap) = new_model(&cfg, &samples);
    let weights = qpm.export_weights().unwrap();
    let long = MparConfig { horizon: 9, ..MparConfig::default() };
    assert!(TreeMpar::new(&weights, long.clone()).is_err());
    assert!(NaiveMpar::new(qpm.clone(), long, Device::Cpu).is_err());
    let huge = MparConfig { deltas: vec![0.0; 7], ..MparConfig::default() };
    assert!(TreeMpar::new(&weights, huge).is_err());
    assert!(
        TreeMpar::new(&weights, MparConfig { deltas: vec![], ..MparConfig::default() }).is_err()
    );
    let mut tree = TreeMpar::new(&weights, MparConfig::default()).unwrap();
    let (history, proposal) = query_parts(&episodes[0], 30, &cfg);
    let short = MparQuery { history: &history, proposal: &proposal[..7], target_g: 10.0 };
    assert!(tree.refine(&short).is_err());
    let json = serde_json::to_string(&MparConfig::default()).unwrap();
    assert_eq!(serde_json::from_str::<MparConfig>(&json).unwrap(), MparConfig::default());
    let yaml_like = r#"{"deltas":[-1,0,1],"horizon":6,"dimension":"pitch"}"#;
    let parsed: MparConfig = serde_json::from_str(yaml_like).unwrap();
    assert_eq!((parsed.threads, parsed.dimension), (2, ActionDimension::Pitch));
}

/// A pour recorded on the simulator by `engine/examples/record_mpar_histories.rs`.
#[derive(serde::Deserialize)]
struct RecordedPour {
    controller: String,
    material: String,
    target_g: f32,
    quantities_g: Vec<f32>,
    poses: Vec<[f32; 6]>,
    actions: Vec<[f32; 6]>,
}

fn recorded_pours() -> Vec<RecordedPour> {
    #[derive(serde::Deserialize)]
    struct Doc {
        pours: Vec<RecordedPour>,
    }
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/recorded_pours.json");
    let text = std::fs::read_to_string(path).expect("the recorded pours fixture");
    serde_json::from_str::<Doc>(&text).expect("fixture parses").pours
}

/// The history at pour tick `t` as the QuaMa controller builds it live (frame s paired with
/// the command after s - 1, the first frame with the first command, or before any command
/// the pose held), and the recorded next K commands as the proposal.
fn recorded_query_parts(
    p: &RecordedPour,
    t: usize,
    cfg: &QpmConfig,
) -> (QpmHistory, Vec<[f32; 6]>) {
    let first = if t == 0 { p.poses[0] } else { p.actions[0] };
    let previous: Vec<[f32; 6]> =
        std::iter::once(first).chain(p.actions[..t].iter().copied()).collect();
    let history = QpmHistory::from_recent(&p.quantities_g[..=t], &previous, cfg.history).unwrap();
    let last = p.actions.len() - 1;
    let proposal = (t..t + cfg.horizon).map(|s| p.actions[s.min(last)]).collect();
    (history, proposal)
}

#[test]
fn mpar_tree_matches_naive_on_histories_recorded_from_simulated_pours() {
    // Real pours (PD and the demonstrator; water, honey, coix), a QPM trained briefly on
    // them, and the frames that matter: the first tick, flow onset, mid-pour and the
    // approach to the target.
    let pours = recorded_pours();
    assert!(pours.len() >= 6, "fixture holds {} pours", pours.len());
    let cfg = QpmConfig::default();
    let samples: Vec<_> = pours
        .iter()
        .flat_map(|p| QpmSample::windows(&p.quantities_g, &p.actions, p.target_g, &cfg).unwrap())
        .collect();
    let (qpm, varmap) = new_model(&cfg, &samples);
    let (before, after) = train(&qpm, &varmap, &samples, 25, 32, 3e-3, 8);
    assert!(after < before, "training moved the loss {before} -> {after}");
    // Exact ties: the argmin itself is compared, not the tie band's choice.
    let mpar = MparConfig { tie_band_g: 0.0, ..MparConfig::default() };
    let mut compared = 0;
    // One pour of each material and controller.
    for (i, p) in pours.iter().enumerate().filter(|(i, _)| i % 4 < 2) {
        let n = p.quantities_g.len();
        let onset = p.quantities_g.iter().position(|&q| q > 0.2).unwrap_or(n / 3);
        let near = p.quantities_g.iter().position(|&q| q > 0.8 * p.target_g).unwrap_or(n - 1);
        let frames = if i == 0 { vec![0, onset, (onset + near) / 2, near] } else { vec![near] };
        for t in frames {
            let (history, proposal) = recorded_query_parts(p, t.min(n - 1), &cfg);
            let query = MparQuery { history: &history, proposal: &proposal, target_g: p.target_g };
            let label = format!("recorded {} {} {} g t{t}", p.controller, p.material, p.target_g);
            compare(&qpm, &mpar, &query, &label);
            compared += 1;
        }
    }
    assert!(compared >= 8, "compared {compared} histories");
}
