//! Per-feature statistics as lerobot keeps them (`stats.json`, `stats/<feature>/<stat>`
//! episode columns): policies normalise their inputs and outputs with them.
//!
//! Quantiles are exact (sorted values, linear interpolation, numpy's default) for each
//! episode and for the whole dataset; lerobot itself approximates the dataset's from a
//! histogram, so ours are what its estimate converges to.

use serde_json::{json, Value};

use super::schema::{self, Feature};
use crate::demo::Episode;

/// Statistics of one feature, one entry per dimension (`count` is the number of frames).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub mean: Vec<f64>,
    /// Population standard deviation (numpy's `std`, ddof 0).
    pub std: Vec<f64>,
    pub q01: Vec<f64>,
    pub q10: Vec<f64>,
    pub q50: Vec<f64>,
    pub q90: Vec<f64>,
    pub q99: Vec<f64>,
    pub count: u64,
}

impl FeatureStats {
    /// Statistics of `columns[d]`, the values of dimension `d` over the same frames.
    pub(crate) fn of(columns: &[Vec<f64>]) -> Self {
        let count = columns.first().map_or(0, |c| c.len() as u64);
        let mut s = FeatureStats {
            min: Vec::new(),
            max: Vec::new(),
            mean: Vec::new(),
            std: Vec::new(),
            q01: Vec::new(),
            q10: Vec::new(),
            q50: Vec::new(),
            q90: Vec::new(),
            q99: Vec::new(),
            count,
        };
        for values in columns {
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            let n = sorted.len() as f64;
            // Shifted by the median so that large, nearly constant values (seeds, global
            // indices) keep their precision: a constant column has std exactly 0.
            let shift = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
            let mean = shift + sorted.iter().map(|v| v - shift).sum::<f64>() / n;
            let var = sorted.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
            s.min.push(sorted.first().copied().unwrap_or(f64::NAN));
            s.max.push(sorted.last().copied().unwrap_or(f64::NAN));
            s.mean.push(mean);
            s.std.push(var.sqrt());
            s.q01.push(quantile(&sorted, 0.01));
            s.q10.push(quantile(&sorted, 0.10));
            s.q50.push(quantile(&sorted, 0.50));
            s.q90.push(quantile(&sorted, 0.90));
            s.q99.push(quantile(&sorted, 0.99));
        }
        s
    }

    /// The per-dimension list of a stat by its lerobot name (all but `count`).
    pub fn by_name(&self, stat: &str) -> Option<&[f64]> {
        Some(match stat {
            "min" => &self.min,
            "max" => &self.max,
            "mean" => &self.mean,
            "std" => &self.std,
            "q01" => &self.q01,
            "q10" => &self.q10,
            "q50" => &self.q50,
            "q90" => &self.q90,
            "q99" => &self.q99,
            _ => return None,
        })
    }

    pub(crate) fn to_json(&self) -> Value {
        let mut map = serde_json::Map::new();
        for stat in schema::STAT_NAMES {
            let value = match self.by_name(stat) {
                Some(list) => json!(list),
                None => json!([self.count]),
            };
            map.insert(stat.to_string(), value);
        }
        Value::Object(map)
    }
}

/// Quantile `q` of ascending `sorted` values, interpolating linearly between neighbours.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let Some(last) = sorted.len().checked_sub(1) else {
        return f64::NAN;
    };
    let h = last as f64 * q;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(last);
    let t = h - lo as f64;
    sorted[lo] + t * (sorted[hi] - sorted[lo])
}

/// Where an episode sits in the dataset: what its index columns hold.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Placement {
    pub episode_index: i64,
    pub first_index: i64,
    pub task_index: i64,
    pub fps_hz: u32,
}

/// LeRobot's `timestamp`: time from the episode's start on the nominal frame clock.
pub(crate) fn nominal_timestamp_s(frame_index: usize, fps_hz: u32) -> f32 {
    (frame_index as f64 / f64::from(fps_hz)) as f32
}

/// The values of `feature` over an episode's frames, one vector per dimension, as the data
/// file holds them (so statistics describe exactly what was written).
pub(crate) fn episode_columns(feature: &Feature, ep: &Episode, at: Placement) -> Vec<Vec<f64>> {
    let n = ep.frames.len();
    let per_frame = |f: &dyn Fn(usize) -> f64| vec![(0..n).map(f).collect::<Vec<f64>>()];
    match feature.key {
        schema::STATE => {
            (0..7).map(|d| ep.frames.iter().map(|fr| f64::from(fr.state[d])).collect()).collect()
        }
        schema::ENV_STATE => (0..2)
            .map(|d| ep.frames.iter().map(|fr| f64::from(fr.environment_state[d])).collect())
            .collect(),
        schema::ACTION => {
            (0..6).map(|d| ep.frames.iter().map(|fr| f64::from(fr.action[d])).collect()).collect()
        }
        schema::TIMESTAMP => per_frame(&|i| f64::from(nominal_timestamp_s(i, at.fps_hz))),
        schema::FRAME_INDEX => per_frame(&|i| i as f64),
        schema::EPISODE_INDEX => per_frame(&|_| at.episode_index as f64),
        schema::INDEX => per_frame(&|i| (at.first_index + i as i64) as f64),
        schema::TASK_INDEX => per_frame(&|_| at.task_index as f64),
        schema::TIME_S => per_frame(&|i| f64::from(ep.frames[i].timestamp_s)),
        schema::ONSET_TILT_DEG => per_frame(&|i| f64::from(ep.frames[i].onset_tilt_deg)),
        schema::SEED => per_frame(&|_| seed_to_i64(ep.seed) as f64),
        // String features carry no statistics.
        _ => Vec::new(),
    }
}

/// Seeds are u64; parquet and lerobot know int64: the bits are kept, so seeds above
/// `i64::MAX` read as negative in pandas and come back unchanged here.
pub(crate) fn seed_to_i64(seed: u64) -> i64 {
    seed as i64
}

pub(crate) fn seed_from_i64(seed: i64) -> u64 {
    seed as u64
}

/// The statistics of every numeric feature over a set of episodes, as `stats.json` holds
/// them: what a trainer normalises with.
pub fn dataset_stats(episodes: &[Episode], fps_hz: u32) -> Vec<(&'static str, FeatureStats)> {
    let mut tasks: Vec<&str> = Vec::new();
    let mut first_index = 0i64;
    let mut columns: Vec<Vec<Vec<f64>>> =
        schema::numeric_features().map(|f| vec![Vec::new(); f.dim]).collect();
    for (i, ep) in episodes.iter().enumerate() {
        let task_index = match tasks.iter().position(|t| *t == ep.task) {
            Some(p) => p,
            None => {
                tasks.push(&ep.task);
                tasks.len() - 1
            }
        };
        let at = Placement {
            episode_index: i as i64,
            first_index,
            task_index: task_index as i64,
            fps_hz,
        };
        for (feature, acc) in schema::numeric_features().zip(columns.iter_mut()) {
            for (d, values) in episode_columns(feature, ep, at).into_iter().enumerate() {
                acc[d].extend(values);
            }
        }
        first_index += ep.frames.len() as i64;
    }
    schema::numeric_features()
        .zip(columns)
        .map(|(f, cols)| (f.key, FeatureStats::of(&cols)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        // numpy.quantile([1, 2, 3, 4, 10], [0.01, 0.1, 0.5, 0.9, 0.99])
        //   = [1.04, 1.4, 3.0, 7.6, 9.76]
        let s = FeatureStats::of(&[vec![4.0, 1.0, 10.0, 3.0, 2.0]]);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(s.q01[0], 1.04), "{}", s.q01[0]);
        assert!(close(s.q10[0], 1.4));
        assert!(close(s.q50[0], 3.0));
        assert!(close(s.q90[0], 7.6));
        assert!(close(s.q99[0], 9.76));
        assert_eq!((s.min[0], s.max[0], s.count), (1.0, 10.0, 5));
        assert!(close(s.mean[0], 4.0));
        // population std of [1, 2, 3, 4, 10] = sqrt(10)
        assert!(close(s.std[0], 10f64.sqrt()));
    }
}
