//! `quama`: the paper's method, and `run`'s default controller. Every tick the skill policy
//! proposes a chunk of K poses, MPAR refines its roll with the delta QPM (the tree search,
//! 3^8 = 6561 candidates by default, Eq. 9 to 13) and the first refined pose is executed.
//!
//! When to stop. MPAR's candidates only nudge the proposal by at most one delta per step,
//! so none of them is "right the container now", yet the stop is the decision that sets
//! the final error (flow goes on while the container rights and the balance lags). The QPM
//! is asked about that plan too: the executor's righting (the upright pose commanded for K
//! ticks, what the demonstrations record after a stop). The container is righted at the
//! first tick where the QPM predicts that righting now still reaches the target,
//! `q_hat_{t+nK}(right now) >= q* - stop_margin_g` (the prediction rolled over n =
//! `righting_horizons` QPM horizons): from then on every tick of tilt only
//! adds to what is in flight. The pour ends once the reading stands still near the target,
//! or goes on when it settled short (`learned::Finish`). Two guards stay whatever the
//! model says: the reading has reached the target (more flow can only overshoot), and the
//! time budget is one period from its end (righting then ends the pour cleanly instead of
//! an abort). A third, the drain guard ([`DrainGuard`]), is configured: a viscous liquid's
//! flow goes on for a while after righting, more than the QPM predicts where the flow is
//! still accelerating, so the container is also righted once the reading plus the present
//! flow over the liquid's drain time reaches the target. The QPM, not the policy, decides
//! when a liquid pour rights: a chunk that rights the container from the flowing range
//! while the QPM says righting now ends short is held at the current tilt for MPAR to
//! refine (`hold_early_righting`).
//!
//! Whatever MPAR picks, a thin liquid's executed tilt is bounded in a gush as
//! `liquid_tilt.json` asks, for BC alike (`super::liquid_tilt`).
//!
//! Ties among MPAR's candidates go to the unrefined proposal (`mpar::select`). The
//! configuration is `quama.json` beside the weights when it exists, else the paper's
//! setting ([`QuamaConfig::default`]). It also names which skill policy proposes for each
//! material class: the shipped one has liquids proposed by the vanilla policy, which
//! poured better under MPAR on the tuning trials (`models/weights/README.md`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::language::profile::MaterialKind;
use candle_core::Device;
use quama_models::mpar::{MparConfig, MparQuery, Refinement, TreeMpar};
use quama_models::policy::{PolicyObservation, POSE_DIM};
use quama_models::qpm::{QpmBatch, QpmHistory, QpmVariant, QpmWeights, ACTION_DIM};
use quama_station::Pose;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::learned::{
    at_station, gate, in_pour_frame, load_json_beside, restart_if_stalled, Finish, Gate,
    LearnedPolicies, LoadedQpm, PolicyVariant, PolicyVariants,
};
use super::shake::{as_the_models_learned, ShakeState};
use super::{ControlError, Controller, Decision, PourContext, PourHistory, Provenance};

/// The configuration file read from the weights folder, when present.
pub const CONFIG_FILE: &str = "quama.json";

/// What the QuaMa controller searches and when it stops.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuamaConfig {
    /// MPAR's delta set, horizon, refined dimension and threads.
    #[serde(default)]
    pub mpar: MparConfig,
    /// Stop once righting now is predicted to land within this of the target, grams (0:
    /// only when it is predicted to reach it).
    #[serde(default)]
    pub stop_margin_g: f64,
    /// QPM horizons the righting prediction is rolled over (each one's predictions become
    /// the next one's history): 1 is the paper's K ticks; more reaches the flow a viscous
    /// liquid keeps giving for seconds after the container is righted.
    #[serde(default = "one")]
    pub righting_horizons: usize,
    /// Which skill policy proposes for each material class (default: the goal-weighted
    /// ones, as in the paper).
    #[serde(default)]
    pub policies: PolicyVariants,
    /// Rights a viscous liquid's pour by its present flow as well (default: none, the
    /// paper's stop by the QPM alone).
    #[serde(default)]
    pub drain_guard: Option<DrainGuard>,
}

/// Stop once `reading + flow x drain time >= target`, for liquids: the flow measured over
/// the last `rate_ticks` periods, the drain time `s_per_decade` seconds for each decade of
/// the liquid's viscosity above 1 mPa s (water 0, honey at 19 000 mPa s 4.3 decades), judged
/// once the reading is `from_fraction` of the target (a first gush is the approach's, and a
/// stop then leaves a pour grams short, to be climbed back to).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrainGuard {
    pub s_per_decade: f64,
    pub from_fraction: f64,
    pub rate_ticks: usize,
}

impl DrainGuard {
    /// Whether the flow now, drained for the liquid's drain time, reaches the target.
    pub fn stops(&self, history: &PourHistory, context: &PourContext) -> bool {
        let MaterialKind::Liquid(liquid) = &context.material.kind else { return false };
        let drain_s = self.s_per_decade * liquid.viscosity_mpa_s.value.max(1.0).log10();
        let (Some(now), Some(flow_g_per_s)) =
            (history.latest(), history.flow_g_per_s(self.rate_ticks))
        else {
            return false;
        };
        if now.quantity_g < self.from_fraction * context.target_g {
            return false;
        }
        flow_g_per_s > 0.0 && now.quantity_g + flow_g_per_s * drain_s >= context.target_g
    }

    fn validate(&self) -> Result<(), &'static str> {
        if !(self.s_per_decade.is_finite() && self.s_per_decade >= 0.0) {
            return Err("drain_guard.s_per_decade must be a number of seconds >= 0");
        }
        if !(0.0..=1.0).contains(&self.from_fraction) {
            return Err("drain_guard.from_fraction must lie in 0..=1");
        }
        if !(1..=20).contains(&self.rate_ticks) {
            return Err("drain_guard.rate_ticks must lie in 1..=20");
        }
        Ok(())
    }
}

fn one() -> usize {
    1
}

impl Default for QuamaConfig {
    /// The paper's MPAR (roll deltas -0.5, 0, +0.5 deg over K = 8, two threads) and the
    /// stop at the predicted target.
    fn default() -> Self {
        QuamaConfig {
            mpar: MparConfig::default(),
            stop_margin_g: 0.0,
            righting_horizons: 1,
            policies: PolicyVariants::default(),
            drain_guard: None,
        }
    }
}

impl QuamaConfig {
    /// `quama.json` in `dir`, or the defaults when there is none. A file that does not
    /// parse is an error naming the file, line and column.
    pub fn load_beside(dir: &Path) -> Result<(Self, Option<PathBuf>), ControlError> {
        let fields = "fields: mpar {deltas, horizon, dimension, threads}, stop_margin_g, \
                      righting_horizons, policies {liquid, granule}: weighted or vanilla, \
                      drain_guard {s_per_decade, from_fraction, rate_ticks}; delete the file \
                      for the defaults";
        Ok(match load_json_beside(dir, CONFIG_FILE, fields, Self::validate)? {
            Some((cfg, path)) => (cfg, Some(path)),
            None => (Self::default(), None),
        })
    }

    fn validate(&self) -> Result<(), &'static str> {
        if !(1..=10).contains(&self.righting_horizons) {
            return Err("righting_horizons must lie in 1..=10");
        }
        if !(self.stop_margin_g.is_finite() && self.stop_margin_g >= 0.0) {
            return Err("stop_margin_g must be a number of grams >= 0");
        }
        self.drain_guard.as_ref().map_or(Ok(()), DrainGuard::validate)
    }
}

/// The models QuaMa runs, loaded once and shared by every controller built from them (an
/// evaluation runs many pours on several threads).
pub struct QuamaModels {
    pub policies: Arc<LearnedPolicies>,
    pub qpm: LoadedQpm,
    pub qpm_weights: QpmWeights,
    pub config: QuamaConfig,
    pub config_file: Option<PathBuf>,
    pub weights_dir: PathBuf,
}

impl QuamaModels {
    /// The skill policies `quama.json` beside them names (else the weighted ones) and
    /// the delta QPM from `dir`.
    pub fn load(dir: &Path) -> Result<Self, ControlError> {
        Self::load_variant(dir, None, QpmVariant::Delta)
    }

    /// Any combination of policy and QPM variant (the ablations); `policy` overrides the
    /// configuration's for both material classes.
    pub fn load_variant(
        dir: &Path,
        policy: Option<PolicyVariant>,
        qpm: QpmVariant,
    ) -> Result<Self, ControlError> {
        let (config, config_file) = QuamaConfig::load_beside(dir)?;
        let variants = policy.map_or(config.policies, PolicyVariants::both);
        let policies = Arc::new(LearnedPolicies::load_each(dir, variants)?);
        let qpm = LoadedQpm::load(dir, qpm)?;
        Self::new(policies, qpm, config, config_file, dir)
    }

    /// From parts already loaded; checks the MPAR configuration against the QPM.
    pub fn new(
        policies: Arc<LearnedPolicies>,
        qpm: LoadedQpm,
        config: QuamaConfig,
        config_file: Option<PathBuf>,
        dir: &Path,
    ) -> Result<Self, ControlError> {
        let qpm_weights =
            qpm.qpm.export_weights().map_err(|e| ControlError::Model(e.to_string()))?;
        config
            .mpar
            .validate(qpm_weights.config.horizon)
            .map_err(|e| ControlError::Model(format!("{e}")))?;
        Ok(QuamaModels {
            policies,
            qpm,
            qpm_weights,
            config,
            config_file,
            weights_dir: dir.to_path_buf(),
        })
    }
}

/// The QPM history at the latest tick of a pour, aligned as the QPM was trained
/// (`QpmSample::windows`): frame `s` is paired with the command after frame `s - 1`, and
/// the first frame with the first command; before any command exists, with the pose the
/// arm holds.
pub fn qpm_history(
    history: &PourHistory,
    context: &PourContext,
    frames: usize,
) -> Result<QpmHistory, ControlError> {
    let quantities: Vec<f32> = history.observations.iter().map(|o| o.quantity_g as f32).collect();
    let first = history
        .actions
        .first()
        .or(history.observations.first().map(|o| &o.pose))
        .ok_or_else(|| ControlError::Unsupported("an empty pour history".into()))?;
    let frame = |pose: &Pose| in_pour_frame(pose, context);
    let previous: Vec<[f32; ACTION_DIM]> = std::iter::once(frame(first))
        .chain(history.actions.iter().take(quantities.len() - 1).map(frame))
        .collect();
    QpmHistory::from_recent(&quantities, &previous, frames)
        .map_err(|e| ControlError::Model(e.to_string()))
}

/// What the last tick decided and why (for tests, traces and the evaluation's plots).
#[derive(Debug, Clone, PartialEq)]
pub struct TickPlan {
    /// The policy's first proposed roll, deg.
    pub proposed_roll_deg: f32,
    /// MPAR's choice; with `restarted`, its action's roll was raised to the proposal's.
    pub refinement: Refinement,
    /// Whether a restart ([`restart_if_stalled`]) set the proposal's climb.
    pub restarted: bool,
    /// The QPM's prediction for righting now, grams.
    pub righting_final_g: f32,
}

/// The QuaMa controller: skill policy, delta QPM and MPAR.
pub struct QuamaController {
    models: Arc<QuamaModels>,
    tree: TreeMpar,
    seed: u64,
    rng: ChaCha8Rng,
    start_s: Option<f64>,
    last_plan: Option<TickPlan>,
    finish: Finish,
    shake: ShakeState,
}

impl QuamaController {
    /// Loads the shipped models from `dir`.
    pub fn load(dir: &Path, seed: u64) -> Result<Self, ControlError> {
        Self::with_models(Arc::new(QuamaModels::load(dir)?), seed)
    }

    /// A controller over models already loaded.
    pub fn with_models(models: Arc<QuamaModels>, seed: u64) -> Result<Self, ControlError> {
        Self::with_threads(models, seed, None)
    }

    /// As [`Self::with_models`] with the tree search's thread count overridden (an
    /// evaluation that already runs one pour per core gives each one thread).
    pub fn with_threads(
        models: Arc<QuamaModels>,
        seed: u64,
        threads: Option<usize>,
    ) -> Result<Self, ControlError> {
        let mut cfg = models.config.mpar.clone();
        if let Some(t) = threads {
            cfg.threads = t;
        }
        let tree = TreeMpar::new(&models.qpm_weights, cfg)
            .map_err(|e| ControlError::Model(e.to_string()))?;
        Ok(QuamaController {
            models,
            tree,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            start_s: None,
            last_plan: None,
            finish: Finish::default(),
            shake: ShakeState::default(),
        })
    }

    /// The last tick's plan, if the last tick planned.
    pub fn last_plan(&self) -> Option<&TickPlan> {
        self.last_plan.as_ref()
    }

    /// The QPM history at the latest tick (see [`qpm_history`]).
    fn qpm_history(
        &self,
        history: &PourHistory,
        context: &PourContext,
    ) -> Result<QpmHistory, ControlError> {
        qpm_history(history, context, self.models.qpm_weights.config.history)
    }

    /// The QPM's predicted quantity `righting_horizons` x K ticks after commanding the
    /// upright pose from now on.
    fn righting_prediction_g(
        &self,
        history: &QpmHistory,
        context: &PourContext,
    ) -> Result<f32, ControlError> {
        let k = self.models.qpm_weights.config.horizon;
        let upright = in_pour_frame(&context.start_pose, context);
        let model = |e: &dyn std::fmt::Display| ControlError::Model(e.to_string());
        let mut history = history.clone();
        let mut last = history.q_now_g;
        for _ in 0..self.models.config.righting_horizons {
            let actions: Vec<f32> = (0..k).flat_map(|_| upright).collect();
            let batch = QpmBatch::for_candidates(&history, actions, k, &Device::Cpu)
                .map_err(|e| model(&e))?;
            let q = self
                .models
                .qpm
                .qpm
                .predict_quantity_g(&batch)
                .and_then(|t| t.to_vec2::<f32>())
                .map_err(|e| model(&e))?;
            let row = q.into_iter().next().unwrap_or_default();
            if row.len() != k || row.iter().any(|v| !v.is_finite()) {
                return Err(ControlError::NotFinite("QPM prediction for righting".into()));
            }
            last = row[k - 1];
            history = history.advanced(&row, &vec![upright; k]).map_err(|e| model(&e))?;
        }
        Ok(last)
    }
}

/// How far below the estimated flow onset a liquid chunk must head for it to count as
/// the policy righting the container, deg. Chosen on the tuning trials (seed 1000, QuaMa
/// liquids MAE): 5 deg 1.047 g, 10 deg 0.945 g, 15 deg 1.084 g, 25 deg 1.390 g; without
/// the hold 1.743 g.
const RIGHTING_BELOW_ONSET_DEG: f32 = 10.0;

/// Holds a liquid chunk that rights the container while the QPM says righting now ends
/// short (a stop would have ended the tick before): the policy learned to right early for
/// liquids that drain on, and a refinement of 0.5 deg a step cannot undo a proposal that
/// falls by 20 deg a tick, so the pour ended grams short, with too little budget left to
/// climb back to the onset (honey at 30 g: 4.90 g short on the tuning trials). Held at the
/// current tilt, MPAR refines from there, and the QPM's righting prediction decides when
/// to right, as [`QuamaConfig::stop_margin_g`] says. Below the band (a first approach, a
/// restart) the chunk is left alone; granules too, where the policy's tilting back meters
/// avalanches. Returns whether it held the chunk.
fn hold_early_righting(
    chunk: &mut [[f32; POSE_DIM]],
    obs: &PolicyObservation,
    context: &PourContext,
) -> bool {
    if context.granular() {
        return false;
    }
    let (roll_now, band_deg) = (obs.pose[3], obs.onset_tilt_deg - RIGHTING_BELOW_ONSET_DEG);
    let rights = chunk.last().is_some_and(|a| a[3] < band_deg);
    if !rights || roll_now < band_deg {
        return false;
    }
    for action in chunk.iter_mut() {
        action[3] = action[3].max(roll_now);
    }
    true
}

impl Controller for QuamaController {
    fn name(&self) -> &str {
        "quama"
    }

    fn provenance(&self) -> Provenance {
        let m = &self.models;
        let mut weights = m.policies.weights();
        weights.push(m.qpm.hash.clone());
        let parameters = serde_json::json!({
            "policies": m.policies.variants,
            "qpm_variant": m.qpm_weights.config.variant,
            "weights_dir": m.weights_dir.display().to_string(),
            "config_file": m.config_file.as_ref().map(|p| p.display().to_string()),
            "mpar": self.tree.config(),
            "stop_margin_g": m.config.stop_margin_g,
            "righting_horizons": m.config.righting_horizons,
            "drain_guard": m.config.drain_guard,
            "granule_shake": m.policies.granule_shake,
            "liquid_tilt": m.policies.liquid_tilt,
            "seed": self.seed,
        });
        Provenance::built_in(self.name(), parameters, weights)
    }

    fn reset(&mut self, _context: &PourContext) -> Result<(), ControlError> {
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
        self.start_s = None;
        self.last_plan = None;
        self.finish.reset();
        self.shake = ShakeState::default();
        Ok(())
    }

    fn act(
        &mut self,
        history: &PourHistory,
        context: &PourContext,
    ) -> Result<Decision, ControlError> {
        if let Gate::Decided(decision) = gate(history, context, &mut self.start_s) {
            return Ok(decision);
        }
        let shake = self.models.policies.shake_for(context);
        let history = &*as_the_models_learned(shake.as_ref(), history, context);
        let qpm_history = self.qpm_history(history, context)?;
        let righting_final_g = self.righting_prediction_g(&qpm_history, context)?;
        let stop = f64::from(righting_final_g)
            >= context.target_g - self.models.config.stop_margin_g
            || self.models.config.drain_guard.is_some_and(|g| g.stops(history, context));

        let loaded = self.models.policies.for_pour(context);
        let obs = loaded.observation(history, context)?;
        let mut chunk = loaded
            .policy
            .propose(&obs, &mut self.rng)
            .map_err(|e| ControlError::Model(e.to_string()))?;
        if let Some(decision) = self.finish.decide(stop, history, context) {
            return Ok(decision);
        }
        let granule_restart = shake.as_ref().and_then(|s| s.restart.as_ref());
        let restarted = restart_if_stalled(&mut chunk, &obs, history, context, granule_restart);
        hold_early_righting(&mut chunk, &obs, context);
        let proposed_roll_deg =
            chunk.first().map(|a| a[3]).ok_or_else(|| ControlError::Model("empty chunk".into()))?;
        let query = MparQuery {
            history: &qpm_history,
            proposal: &chunk,
            target_g: context.target_g as f32,
        };
        let mut refinement =
            self.tree.refine(&query).map_err(|e| ControlError::Model(e.to_string()))?;
        if restarted {
            // The restart's climb is the least the executed action takes. Where the flow
            // is slow the QPM tells the candidates apart by hundredths of a gram (honey
            // from jar D: 17.29 against 17.24 g predicted, 4 g short), and the search took
            // the creep back tick after tick until the budget ran out. MPAR may still add
            // to the climb; the QPM's righting prediction still decides the stop.
            refinement.action[3] = refinement.action[3].max(proposed_roll_deg);
        }
        if let Some(shake) = &shake {
            self.shake.apply(shake, &mut refinement.action, obs.onset_tilt_deg, history, context);
        }
        if let Some(tilt) = self.models.policies.liquid_tilt_for(context) {
            tilt.apply(&mut refinement.action, obs.onset_tilt_deg, history, context);
        }
        if refinement.action.iter().any(|v| !v.is_finite()) {
            return Err(ControlError::NotFinite("refined action".into()));
        }
        let action = at_station(&refinement.action, context);
        self.last_plan =
            Some(TickPlan { proposed_roll_deg, refinement, restarted, righting_final_g });
        Ok(Decision::Move(action))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::control::learned::default_weights_dir;

    fn config_in(text: &str) -> (tempfile::TempDir, Result<QuamaConfig, ControlError>) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(CONFIG_FILE), text).unwrap();
        let loaded = QuamaConfig::load_beside(dir.path()).map(|(c, _)| c);
        (dir, loaded)
    }

    /// The observation after a still second at `roll_deg`, 12 g poured.
    fn held_at(roll_deg: f64, ctx: &PourContext) -> PolicyObservation {
        let h = crate::run::control::test_history(&[12.0; 12], roll_deg);
        crate::run::control::learned::policy_observation(&h, ctx, 5, 30.0).unwrap()
    }

    /// A chunk from the observation's tilt to `to_deg` in equal steps.
    fn chunk_to(obs: &PolicyObservation, to_deg: f32) -> Vec<[f32; POSE_DIM]> {
        let from = obs.pose[3];
        (1..=8)
            .map(|k| {
                let mut a = obs.pose;
                a[3] = from + (to_deg - from) * k as f32 / 8.0;
                a
            })
            .collect()
    }

    #[test]
    fn a_liquid_chunk_that_rights_the_container_early_is_held_at_the_current_tilt() {
        let ctx = crate::run::control::test_context("water");
        let onset = held_at(0.0, &ctx).onset_tilt_deg;
        // Pouring just past the onset, the policy rights the container: held.
        let pouring = held_at(f64::from(onset) + 2.0, &ctx);
        let mut chunk = chunk_to(&pouring, 5.0);
        assert!(hold_early_righting(&mut chunk, &pouring, &ctx));
        assert!(chunk.iter().all(|a| a[3] == pouring.pose[3]), "{chunk:?}");
        // Easing off within the band, climbing, or righting from below it: left alone.
        for (obs, to_deg) in [
            (&pouring, onset - 5.0),
            (&pouring, onset + 6.0),
            (&held_at(f64::from(onset) - 15.0, &ctx), 0.0),
        ] {
            let before = chunk_to(obs, to_deg);
            let mut chunk = before.clone();
            assert!(!hold_early_righting(&mut chunk, obs, &ctx), "to {to_deg}");
            assert_eq!(chunk, before);
        }
        // Granules tilt back to meter avalanches: never held.
        let coix = crate::run::control::test_context("coix");
        let grains = held_at(f64::from(held_at(0.0, &coix).onset_tilt_deg) + 2.0, &coix);
        let mut chunk = chunk_to(&grains, 5.0);
        assert!(!hold_early_righting(&mut chunk, &grains, &coix));
    }

    /// Recorded: honey from jar D on the built-in station (`pour 1 tbsp honey from D`, seed
    /// 0), 10.5 s in, 16 g of 21 g poured, trickling 0.2 g/s at 50 deg.
    const HONEY_JAR_D_TRICKLE: &str = include_str!("testdata/honey_jar_d_trickle.json");

    #[test]
    fn a_restarted_pour_executes_at_least_the_restarts_climb() {
        let models = Arc::new(QuamaModels::load(&default_weights_dir()).unwrap());
        let history: PourHistory = serde_json::from_str(HONEY_JAR_D_TRICKLE).unwrap();
        let library = crate::ProfileLibrary::builtin().unwrap();
        let ctx = PourContext {
            target_g: 21.0,
            start_pose: Pose::new(400.0, 0.0, 180.0, 0.0, 0.0, 0.0),
            max_tilt_deg: 125.0,
            container: library.container("D").unwrap().clone(),
            fill_g: 500.0,
            scale: quama_station::ScaleInfo {
                resolution_g: Some(0.01),
                update_hz: Some(10.0),
                lag_s: Some(0.16),
                capacity_g: Some(2200.0),
            },
            ..crate::run::control::test_context("honey")
        };
        let roll_now = history.latest().unwrap().pose.roll_deg as f32;
        let mut taken_back = 0;
        for seed in 0..6 {
            let mut controller = QuamaController::with_models(models.clone(), seed).unwrap();
            controller.reset(&ctx).unwrap();
            let Decision::Move(pose) = controller.act(&history, &ctx).unwrap() else {
                panic!("seed {seed}: not a move");
            };
            let plan = controller.last_plan().unwrap();
            assert!(plan.restarted, "seed {seed}: no restart");
            assert!(plan.proposed_roll_deg > roll_now, "seed {seed}: the restart does not climb");
            let roll = pose.roll_deg as f32;
            assert!(roll >= plan.proposed_roll_deg - 1e-4, "{roll} < {}", plan.proposed_roll_deg);
            taken_back += usize::from(plan.refinement.deltas[0] < 0.0);
        }
        // The case the rule is for: the search alone would have tilted back.
        assert!(taken_back > 0, "no search chose to take the climb back");
    }

    #[test]
    fn the_drain_guard_rights_a_viscous_flow_that_will_reach_the_target() {
        let guard = DrainGuard { s_per_decade: 0.1, from_fraction: 0.5, rate_ticks: 2 };
        let honey = crate::run::control::test_context("honey");
        // 16 g read, rising 1 g a tick: 10 g/s over honey's 0.43 s reaches 20 g.
        let rising = crate::run::control::test_history(&[12.0, 13.0, 14.0, 15.0, 16.0], 60.0);
        assert!(guard.stops(&rising, &honey));
        // Water drains at once (1.002 mPa s: 0.1 ms), and coix is no liquid.
        assert!(!guard.stops(&rising, &crate::run::control::test_context("water")));
        assert!(!guard.stops(&rising, &crate::run::control::test_context("coix")));
        // Slower, or still short of the fraction, or falling: poured on.
        let slow = crate::run::control::test_history(&[15.0, 15.2, 15.4, 15.6, 15.8], 60.0);
        assert!(!guard.stops(&slow, &honey));
        let early = crate::run::control::test_history(&[0.0, 3.0, 6.0, 9.0], 60.0);
        assert!(!guard.stops(&early, &honey));
        let falling = crate::run::control::test_history(&[19.0, 18.0, 17.0], 60.0);
        assert!(!guard.stops(&falling, &honey));
        // Too short a history to measure the flow.
        assert!(!guard.stops(&crate::run::control::test_history(&[19.5, 19.9], 60.0), &honey));
    }

    #[test]
    fn a_drain_guard_out_of_range_is_an_error_naming_the_field() {
        let (_dir, cfg) = config_in(
            r#"{"drain_guard": {"s_per_decade": 0.1, "from_fraction": 0.5, "rate_ticks": 2}}"#,
        );
        assert_eq!(cfg.unwrap().drain_guard.map(|g| g.rate_ticks), Some(2));
        for (bad, field) in [
            (r#"{"s_per_decade": -1, "from_fraction": 0.5, "rate_ticks": 2}"#, "s_per_decade"),
            (r#"{"s_per_decade": 0.1, "from_fraction": 2, "rate_ticks": 2}"#, "from_fraction"),
            (r#"{"s_per_decade": 0.1, "from_fraction": 0.5, "rate_ticks": 0}"#, "rate_ticks"),
        ] {
            let (_dir, cfg) = config_in(&format!(r#"{{"drain_guard": {bad}}}"#));
            let e = cfg.unwrap_err().to_string();
            assert!(e.contains(&format!("drain_guard.{field}")), "{e}");
        }
    }

    #[test]
    fn each_material_class_may_name_its_policy_and_the_rest_stay_weighted() {
        let (_dir, cfg) = config_in(r#"{"policies": {"liquid": "vanilla"}}"#);
        let cfg = cfg.unwrap();
        assert_eq!(cfg.policies.liquid, PolicyVariant::Vanilla);
        assert_eq!(cfg.policies.granule, PolicyVariant::Weighted);
        assert_eq!(cfg.mpar, MparConfig::default());
        let (_dir, cfg) = config_in("{}");
        assert_eq!(cfg.unwrap().policies, PolicyVariants::both(PolicyVariant::Weighted));
    }

    #[test]
    fn a_policy_the_config_cannot_name_is_an_error_with_its_place() {
        let (dir, cfg) = config_in("{\n  \"policies\": {\"liquid\": \"plain\"}\n}\n");
        let e = cfg.unwrap_err().to_string();
        let file = dir.path().join(CONFIG_FILE);
        assert!(e.contains(&format!("{}:2:", file.display())), "{e}");
        assert!(e.contains("weighted or vanilla"), "{e}");
    }

    #[test]
    fn the_shipped_quama_proposes_with_the_policies_its_config_names() {
        let dir = default_weights_dir();
        let (cfg, file) = QuamaConfig::load_beside(&dir).unwrap();
        assert!(file.is_some(), "models/weights ships a {CONFIG_FILE}");
        let models = QuamaModels::load(&dir).unwrap();
        assert_eq!(models.policies.variants, cfg.policies);
        let controller = QuamaController::with_models(Arc::new(models), 0).unwrap();
        let parameters = controller.provenance().parameters;
        assert_eq!(parameters["policies"], serde_json::to_value(cfg.policies).unwrap());
        // The ablations override the configuration for both classes.
        let weighted =
            QuamaModels::load_variant(&dir, Some(PolicyVariant::Weighted), QpmVariant::Delta)
                .unwrap();
        assert_eq!(weighted.policies.variants, PolicyVariants::both(PolicyVariant::Weighted));
    }
}
