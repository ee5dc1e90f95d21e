//! The skill policy of QuaMa (paper section IV-B): from the current observation (pose,
//! quantity, target, the last few quantity changes) it proposes a chunk of K future 6D
//! end-effector poses, which MPAR then refines against the QPM.
//!
//! Two heads over one decoder network ([`PolicyHead`]): an ACT-style chunk regressor for
//! liquids and a DDPM-trained, DDIM-sampled diffusion head for granules. Both are trained
//! by goal-aware weighted behaviour cloning (Eq. 4 and 5, [`batch_weights`]); `Vanilla`
//! weighting gives the ablation.
//!
//! Normalisation: the network sees observation features standardised with the training
//! set's mean and std and predicts the chunk relative to the current pose
//! (`action[t+k] - pose[t]`, angles wrapped to [-180, 180)), standardised per chunk step
//! and pose dimension ([`PolicyNormalisation`]). [`SkillPolicy::propose`] undoes both and
//! returns absolute poses.

mod config;
mod net;
mod sample;

use candle_core::{Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub use config::{DiffusionConfig, HandInput, PolicyConfig, PolicyHead, Weighting};
pub use sample::{
    batch_weights, goal_weight, Hand, PolicyNormalisation, PolicyObservation, PolicySample,
    POSE_DIM,
};

use crate::demo::wrap_deg;
use crate::demo::Episode;
use crate::train::{
    self, fit_judged, held_out, seeded_var_builder, split_episodes, DatasetSummary, EpochProgress,
    FitConfig, FitReport, ModelCard, Phase, TrainError, WeightsMeta,
};
use net::{timestep_embedding, ChunkNet};

/// The `kind` of skill-policy weight files and cards.
pub const POLICY_KIND: &str = "skill_policy";

/// Why the policy could not be built, trained, saved or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    #[error("tensor computation: {0}")]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error("invalid policy setting {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: &'static str },
    #[error("observation has {found} quantity changes, the policy takes {expected}")]
    HistoryLength { expected: usize, found: usize },
    #[error("the target quantity must be positive, got {0} g")]
    NonPositiveTarget(f32),
    #[error("a non-finite number in the {0}")]
    NonFinite(&'static str),
    #[error("an observation needs at least the current quantity")]
    EmptyHistory,
    #[error("no training samples (the episodes have no frames)")]
    NoSamples,
    #[error("a sample's chunk is not {expected} poses long")]
    ChunkLength { expected: usize },
    #[error("the normalisation does not fit this config's feature or chunk sizes")]
    NormalisationMismatch,
    #[error("the {what} in the weight file cannot be read: {source}")]
    Meta { what: &'static str, source: serde_json::Error },
}

/// The squared-cosine DDPM schedule (Nichol and Dhariwal), as Diffusion Policy uses.
#[derive(Debug, Clone)]
struct Schedule {
    /// Cumulative signal fraction alpha-bar for t = 0..T.
    alpha_bar: Vec<f64>,
}

impl Schedule {
    fn cosine(steps: usize) -> Self {
        let f = |t: f64| {
            ((t / steps as f64 + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2)
        };
        let mut product = 1.0;
        let alpha_bar = (0..steps)
            .map(|t| {
                let beta = (1.0 - f(t as f64 + 1.0) / f(t as f64)).min(0.999);
                product *= 1.0 - beta;
                product
            })
            .collect();
        Schedule { alpha_bar }
    }

    /// DDIM timesteps from T-1 down to 0, evenly spaced.
    fn inference_timesteps(&self, steps: usize) -> Vec<usize> {
        let last = self.alpha_bar.len() - 1;
        if steps == 1 {
            return vec![last];
        }
        (0..steps).rev().map(|i| (i * last + (steps - 1) / 2) / (steps - 1)).collect()
    }
}

/// A mini-batch ready for [`SkillPolicy::loss`]: normalised tensors, batch-normalised
/// weights and, for the diffusion head, the drawn timesteps and noise.
pub struct PolicyBatch {
    features: Tensor,
    actions: Tensor,
    weights: Tensor,
    diffusion: Option<DiffusionDraw>,
    /// The normalised weights, for inspection (they sum to one).
    pub weights_host: Vec<f32>,
}

struct DiffusionDraw {
    time: Tensor,
    signal: Tensor,
    noise_scale: Tensor,
    noise: Tensor,
}

/// The skill policy: config, normalisation and network.
pub struct SkillPolicy {
    cfg: PolicyConfig,
    normalisation: PolicyNormalisation,
    net: ChunkNet,
    schedule: Option<Schedule>,
    device: Device,
}

impl SkillPolicy {
    /// Builds the network with its variables from `vb` (created if missing, as with
    /// [`seeded_var_builder`], or taken from a loaded store).
    pub fn new(
        cfg: PolicyConfig,
        normalisation: PolicyNormalisation,
        vb: VarBuilder,
    ) -> Result<Self, PolicyError> {
        cfg.validate()?;
        normalisation.check(&cfg)?;
        let net = ChunkNet::new(&cfg, vb.clone())?;
        let schedule = match cfg.head {
            PolicyHead::Act => None,
            PolicyHead::Diffusion => Some(Schedule::cosine(cfg.diffusion.train_steps)),
        };
        Ok(SkillPolicy { cfg, normalisation, net, schedule, device: vb.device().clone() })
    }

    pub fn config(&self) -> &PolicyConfig {
        &self.cfg
    }

    pub fn normalisation(&self) -> &PolicyNormalisation {
        &self.normalisation
    }

    /// The largest target it was trained on, grams ([`PolicyNormalisation::largest_target_g`]).
    pub fn largest_target_g(&self) -> f32 {
        self.normalisation.largest_target_g(&self.cfg)
    }

    /// Normalised features (B, F) of observations.
    fn feature_tensor<'a>(
        &self,
        observations: impl ExactSizeIterator<Item = &'a PolicyObservation>,
    ) -> Result<Tensor, PolicyError> {
        let b = observations.len();
        let mut data = Vec::with_capacity(b * self.cfg.feature_dim());
        for obs in observations {
            data.extend(self.normalisation.features(&obs.features(&self.cfg)?));
        }
        Ok(Tensor::from_vec(data, (b, self.cfg.feature_dim()), &self.device)?)
    }

    /// Prepares a batch. `rng` draws the diffusion timesteps and noise (unused by ACT).
    pub fn batch<R: Rng + ?Sized>(
        &self,
        samples: &[&PolicySample],
        rng: &mut R,
    ) -> Result<PolicyBatch, PolicyError> {
        if samples.is_empty() {
            return Err(PolicyError::NoSamples);
        }
        let b = samples.len();
        let k = self.cfg.chunk_len;
        let features = self.feature_tensor(samples.iter().map(|s| &s.observation))?;
        let mut actions = Vec::with_capacity(b * k * POSE_DIM);
        for s in samples {
            if s.relative_chunk.len() != k {
                return Err(PolicyError::ChunkLength { expected: k });
            }
            let n = &self.normalisation;
            let flat = s.relative_chunk.iter().flatten();
            actions.extend(
                flat.zip(&n.action_mean).zip(&n.action_std).map(|((x, m), sd)| (x - m) / sd),
            );
        }
        let actions = Tensor::from_vec(actions, (b, k, POSE_DIM), &self.device)?;
        let scale = self.normalisation.quantity_scale_g;
        let distances: Vec<f32> =
            samples.iter().map(|s| s.observation.weighting_distance(scale)).collect();
        let weights_host = batch_weights(&distances, self.cfg.alpha, self.cfg.weighting);
        let weights = Tensor::from_slice(&weights_host, b, &self.device)?;
        let diffusion = match &self.schedule {
            None => None,
            Some(schedule) => {
                let steps = schedule.alpha_bar.len();
                let ts: Vec<usize> = (0..b).map(|_| rng.gen_range(0..steps)).collect();
                let signal: Vec<f32> =
                    ts.iter().map(|&t| schedule.alpha_bar[t].sqrt() as f32).collect();
                let scale: Vec<f32> =
                    ts.iter().map(|&t| (1.0 - schedule.alpha_bar[t]).sqrt() as f32).collect();
                let noise: Vec<f32> =
                    (0..b * k * POSE_DIM).map(|_| rng.sample::<f32, _>(StandardNormal)).collect();
                Some(DiffusionDraw {
                    time: timestep_embedding(&ts, self.cfg.d_model, &self.device)?,
                    signal: Tensor::from_vec(signal, (b, 1, 1), &self.device)?,
                    noise_scale: Tensor::from_vec(scale, (b, 1, 1), &self.device)?,
                    noise: Tensor::from_vec(noise, (b, k, POSE_DIM), &self.device)?,
                })
            }
        };
        Ok(PolicyBatch { features, actions, weights, diffusion, weights_host })
    }

    /// Eq. 5: the weighted mean over the batch of each sample's squared error, averaged
    /// over the chunk's K x 6 values: of the chunk itself (ACT), or of the predicted noise
    /// (diffusion, the DDPM epsilon objective).
    pub fn loss(&self, batch: &PolicyBatch) -> candle_core::Result<Tensor> {
        let error = match (&self.schedule, &batch.diffusion) {
            (None, _) => (self.net.chunk(&batch.features)? - &batch.actions)?,
            (Some(_), Some(draw)) => {
                let noisy = (batch.actions.broadcast_mul(&draw.signal)?
                    + draw.noise.broadcast_mul(&draw.noise_scale)?)?;
                let tokens = self.net.encode(&batch.features)?;
                (self.net.noise(&tokens, &noisy, &draw.time)? - &draw.noise)?
            }
            (Some(_), None) => candle_core::bail!("a diffusion batch needs drawn noise"),
        };
        let per_sample = error.sqr()?.mean((1, 2))?;
        (per_sample * &batch.weights)?.sum_all()
    }

    /// The next K absolute poses for one observation. `rng` seeds the diffusion head's
    /// initial noise (the ACT head is deterministic and ignores it).
    pub fn propose<R: Rng + ?Sized>(
        &self,
        obs: &PolicyObservation,
        rng: &mut R,
    ) -> Result<Vec<[f32; POSE_DIM]>, PolicyError> {
        let features = self.feature_tensor(std::iter::once(obs))?;
        let k = self.cfg.chunk_len;
        let normalised = match &self.schedule {
            None => self.net.chunk(&features)?,
            Some(schedule) => self.sample_ddim(schedule, &features, rng)?,
        };
        let flat = normalised.flatten_all()?.to_vec1::<f32>()?;
        let n = &self.normalisation;
        let mut poses = Vec::with_capacity(k);
        for step in 0..k {
            let mut pose = [0.0; POSE_DIM];
            for (d, p) in pose.iter_mut().enumerate() {
                let i = step * POSE_DIM + d;
                let absolute = obs.pose[d] + flat[i] * n.action_std[i] + n.action_mean[i];
                *p = if d >= 3 { wrap_deg(absolute) } else { absolute };
            }
            if pose.iter().any(|x| !x.is_finite()) {
                return Err(PolicyError::NonFinite("proposed chunk"));
            }
            poses.push(pose);
        }
        Ok(poses)
    }

    /// Deterministic DDIM (eta = 0) from Gaussian noise, clipping the denoised estimate.
    fn sample_ddim<R: Rng + ?Sized>(
        &self,
        schedule: &Schedule,
        features: &Tensor,
        rng: &mut R,
    ) -> Result<Tensor, PolicyError> {
        let k = self.cfg.chunk_len;
        let clip = f64::from(self.cfg.diffusion.sample_clip);
        let noise: Vec<f32> =
            (0..k * POSE_DIM).map(|_| rng.sample::<f32, _>(StandardNormal)).collect();
        let mut x = Tensor::from_vec(noise, (1, k, POSE_DIM), &self.device)?;
        let tokens = self.net.encode(features)?.detach();
        let timesteps = schedule.inference_timesteps(self.cfg.diffusion.inference_steps);
        for (i, &t) in timesteps.iter().enumerate() {
            let ab = schedule.alpha_bar[t];
            let time = timestep_embedding(&[t], self.cfg.d_model, &self.device)?;
            // Detached: sampling needs no gradient graph through the network's variables.
            let eps = self.net.noise(&tokens, &x, &time)?.detach();
            let x0 = ((&x - (eps * (1.0 - ab).sqrt())?)? / ab.sqrt())?.clamp(-clip, clip)?;
            x = match timesteps.get(i + 1) {
                None => x0,
                Some(&prev) => {
                    let ab_prev = schedule.alpha_bar[prev];
                    // The noise direction consistent with the clipped estimate.
                    let eps = ((&x - (&x0 * ab.sqrt())?)? / (1.0 - ab).sqrt())?;
                    ((x0 * ab_prev.sqrt())? + (eps * (1.0 - ab_prev).sqrt())?)?
                }
            };
        }
        Ok(x)
    }

    /// Errors of proposals against the demonstrated chunks of `samples` in physical units
    /// (the loss is in normalised units and weighted, so it says little to a person).
    /// At most `max_samples`, evenly strided; `seed` seeds the diffusion head's noise.
    pub fn evaluate(
        &self,
        samples: &[PolicySample],
        max_samples: usize,
        seed: u64,
    ) -> Result<PolicyMetrics, PolicyError> {
        let stride = samples.len().div_ceil(max_samples.max(1)).max(1);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut position, mut angle, mut roll) = (0.0f64, 0.0f64, 0.0f64);
        let (mut near_roll, mut near_count, mut count) = (0.0f64, 0usize, 0usize);
        for sample in samples.iter().step_by(stride) {
            let obs = &sample.observation;
            let chunk = self.propose(obs, &mut rng)?;
            let near = obs.goal_distance() < NEAR_GOAL;
            for (pose, rel) in chunk.iter().zip(&sample.relative_chunk) {
                let err = |d: usize| {
                    let e = pose[d] - obs.pose[d] - rel[d];
                    f64::from(if d >= 3 { wrap_deg(e) } else { e }.abs())
                };
                position += (0..3).map(err).sum::<f64>() / 3.0;
                angle += (3..6).map(err).sum::<f64>() / 3.0;
                roll += err(3);
                if near {
                    near_roll += err(3);
                }
            }
            count += 1;
            near_count += usize::from(near);
        }
        let per_pose = (count * self.cfg.chunk_len).max(1) as f64;
        Ok(PolicyMetrics {
            samples: count,
            position_mae_mm: position / per_pose,
            angle_mae_deg: angle / per_pose,
            roll_mae_deg: roll / per_pose,
            near_goal_samples: near_count,
            near_goal_roll_mae_deg: (near_count > 0)
                .then(|| near_roll / (near_count * self.cfg.chunk_len) as f64),
        })
    }

    /// Writes the weights with the config and normalisation in the file's header.
    pub fn save(&self, varmap: &VarMap, path: &std::path::Path) -> Result<(), PolicyError> {
        let meta = WeightsMeta {
            kind: POLICY_KIND.to_string(),
            config: to_json(&self.cfg, "policy config")?,
            normalisation: to_json(&self.normalisation, "policy normalisation")?,
        };
        Ok(train::save_weights(varmap, &meta, path)?)
    }

    /// Rebuilds a policy from a weight file alone; returns its variable store too.
    pub fn load(path: &std::path::Path, device: &Device) -> Result<(Self, VarMap), PolicyError> {
        let (meta, tensors) = train::read_weights(path, device)?;
        if meta.kind != POLICY_KIND {
            return Err(TrainError::KindMismatch {
                expected: POLICY_KIND.into(),
                found: meta.kind,
            }
            .into());
        }
        let cfg: PolicyConfig = serde_json::from_value(meta.config)
            .map_err(|source| PolicyError::Meta { what: "policy config", source })?;
        let normalisation: PolicyNormalisation = serde_json::from_value(meta.normalisation)
            .map_err(|source| PolicyError::Meta { what: "policy normalisation", source })?;
        let varmap = VarMap::new();
        let policy = SkillPolicy::new(cfg, normalisation, seeded_var_builder(&varmap, 0, device))?;
        train::load_into_varmap(&varmap, tensors)?;
        Ok((policy, varmap))
    }
}

/// Goal distance `|q_t - q*| / q*` under which a sample counts as near the goal (the last
/// tenth of the pour, where stopping is decided).
pub const NEAR_GOAL: f32 = 0.1;

/// Proposal errors in physical units, averaged over samples and the K poses of a chunk.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PolicyMetrics {
    pub samples: usize,
    /// Mean absolute error of x, y, z (mm).
    pub position_mae_mm: f64,
    /// Mean absolute error of roll, pitch, yaw (deg).
    pub angle_mae_deg: f64,
    /// Of roll alone, the tilt that pours (deg).
    pub roll_mae_deg: f64,
    pub near_goal_samples: usize,
    /// Roll error on samples within [`NEAR_GOAL`] of the target: what the goal-aware
    /// weighting is there to improve. `None` when no sample is that near.
    pub near_goal_roll_mae_deg: Option<f64>,
}

fn to_json<T: serde::Serialize>(
    value: &T,
    what: &'static str,
) -> Result<serde_json::Value, PolicyError> {
    serde_json::to_value(value).map_err(|source| PolicyError::Meta { what, source })
}

/// A trained policy with what its card needs.
pub struct TrainedPolicy {
    pub policy: SkillPolicy,
    pub varmap: VarMap,
    pub report: FitReport,
    /// On the validation samples (the training samples when there are none).
    pub metrics: PolicyMetrics,
    pub dataset: DatasetSummary,
    pub fit_config: FitConfig,
    pub command: String,
}

impl TrainedPolicy {
    /// Saves the weights to `weights` and the JSON and Markdown cards beside them.
    pub fn save(&self, weights: &std::path::Path) -> Result<ModelCard, PolicyError> {
        self.policy.save(&self.varmap, weights)?;
        let cfg = self.policy.config();
        let head = match cfg.head {
            PolicyHead::Act => "ACT chunk regressor",
            PolicyHead::Diffusion => "diffusion head (DDPM, DDIM sampling)",
        };
        let weighting = match cfg.weighting {
            Weighting::Goal => format!("goal-weighted BC, alpha {}", cfg.alpha),
            Weighting::Vanilla => "vanilla BC".to_string(),
        };
        let card = ModelCard {
            kind: POLICY_KIND.to_string(),
            summary: format!(
                "Skill policy, {head}, {weighting}, chunk of {} poses.",
                cfg.chunk_len
            ),
            weights_file: weights
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            weights_sha256: train::file_sha256(weights)?,
            parameters: parameter_count(&self.varmap)?,
            config: to_json(cfg, "policy config")?,
            normalisation: to_json(self.policy.normalisation(), "policy normalisation")?,
            dataset: self.dataset.clone(),
            fit_config: self.fit_config.clone(),
            fit: self.report.clone(),
            metrics: to_json(&self.metrics, "policy metrics")?,
            seed: self.fit_config.seed,
            command: self.command.clone(),
        };
        card.write_beside(weights)?;
        Ok(card)
    }
}

/// Number of scalar parameters in a store.
pub fn parameter_count(varmap: &VarMap) -> Result<usize, PolicyError> {
    let data = varmap.data().lock().map_err(|_| TrainError::Poisoned)?;
    Ok(data.values().map(|v| v.elem_count()).sum())
}

/// Samples the card's metrics are computed on, at most (a second or two of proposals).
const METRIC_SAMPLES: usize = 512;

/// Trains a skill policy on `episodes`: split by episode (`validation_fraction`, seeded by
/// `fit_config.seed`), normalisation fitted on the training side, seeded initial weights,
/// then [`fit`]. `command` is recorded in the card as the way to rebuild the weights.
pub fn train_policy(
    episodes: &[Episode],
    cfg: PolicyConfig,
    fit_config: &FitConfig,
    validation_fraction: f64,
    command: &str,
    progress: impl FnMut(&EpochProgress),
) -> Result<TrainedPolicy, PolicyError> {
    let no_judge = |_: &SkillPolicy, _: &VarMap, _: usize| Ok(None);
    train_policy_judged(episodes, cfg, fit_config, validation_fraction, command, no_judge, progress)
}

/// Why a judge could not score an epoch (it pours on a simulator the models crate does not
/// know, so its errors come as they are).
pub type JudgeError = Box<dyn std::error::Error + Send + Sync>;

/// [`train_policy`], keeping the epoch that `judge` scores best (see
/// [`crate::train::fit_judged`]). `judge(policy, varmap, epoch)` sees the weights as they
/// are after that epoch; it may save them (`policy.save(varmap, path)`) and pour with them.
pub fn train_policy_judged(
    episodes: &[Episode],
    cfg: PolicyConfig,
    fit_config: &FitConfig,
    validation_fraction: f64,
    command: &str,
    mut judge: impl FnMut(&SkillPolicy, &VarMap, usize) -> Result<Option<f64>, JudgeError>,
    progress: impl FnMut(&EpochProgress),
) -> Result<TrainedPolicy, PolicyError> {
    cfg.validate()?;
    let split = split_episodes(episodes.len(), validation_fraction, fit_config.seed)?;
    let samples_of = |indices: &[usize]| -> Result<Vec<PolicySample>, PolicyError> {
        let mut all = Vec::new();
        for &i in indices {
            all.extend(PolicySample::from_episode(&episodes[i], &cfg)?);
        }
        Ok(all)
    };
    let train_samples = samples_of(&split.train)?;
    let validation_samples = samples_of(&split.validation)?;
    let normalisation = PolicyNormalisation::fit(&train_samples, &cfg)?;
    let device = Device::Cpu;
    let varmap = VarMap::new();
    let policy = SkillPolicy::new(
        cfg,
        normalisation,
        seeded_var_builder(&varmap, fit_config.seed, &device),
    )?;
    let mut train_rng = ChaCha8Rng::seed_from_u64(fit_config.seed ^ 0x0d1f_f051_0a5e);
    let report = fit_judged(
        &varmap,
        &train_samples,
        &validation_samples,
        fit_config,
        |samples, ctx| {
            let batch = match ctx.phase {
                Phase::Train => policy.batch(samples, &mut train_rng),
                // The same noise for a validation batch every epoch.
                Phase::Validation => {
                    policy.batch(samples, &mut ChaCha8Rng::seed_from_u64(ctx.batch as u64))
                }
            }
            .map_err(candle_core::Error::wrap)?;
            policy.loss(&batch)
        },
        |epoch| {
            judge(&policy, &varmap, epoch).map_err(|source| TrainError::Judge { epoch, source })
        },
        progress,
    )?;
    let judged = held_out(&train_samples, &validation_samples);
    let metrics = policy.evaluate(judged, METRIC_SAMPLES, fit_config.seed)?;
    let dataset = DatasetSummary::of_split(episodes, &split, &train_samples, &validation_samples);
    Ok(TrainedPolicy {
        policy,
        varmap,
        report,
        metrics,
        dataset,
        fit_config: fit_config.clone(),
        command: command.to_string(),
    })
}
