//! Train/validation split by episode.
//!
//! Frames of one pour are strongly correlated (10 Hz, smooth motion), so a frame-level split
//! would leak: the validation loss would track memorisation of neighbouring frames. The
//! split is therefore over episode indices, and every sample inherits its episode's side.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::TrainError;

/// Episode indices on each side of the split, each sorted ascending.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeSplit {
    pub train: Vec<usize>,
    pub validation: Vec<usize>,
}

/// Splits `episodes` indices into training and validation, `validation_fraction` of them
/// (rounded, at least one and at most `episodes - 1` when the fraction is positive) drawn
/// by a ChaCha8 shuffle seeded with `seed`. A fraction of 0 puts everything in training.
pub fn split_episodes(
    episodes: usize,
    validation_fraction: f64,
    seed: u64,
) -> Result<EpisodeSplit, TrainError> {
    if !(0.0..1.0).contains(&validation_fraction) {
        return Err(TrainError::InvalidConfig {
            field: "validation_fraction",
            reason: "must lie in [0, 1)",
        });
    }
    if episodes == 0 {
        return Err(TrainError::EmptyTrainingSet);
    }
    let validation_count = if validation_fraction == 0.0 || episodes < 2 {
        0
    } else {
        ((episodes as f64 * validation_fraction).round() as usize).clamp(1, episodes - 1)
    };
    let mut order: Vec<usize> = (0..episodes).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut validation = order[..validation_count].to_vec();
    let mut train = order[validation_count..].to_vec();
    validation.sort_unstable();
    train.sort_unstable();
    Ok(EpisodeSplit { train, validation })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_disjoint_complete_and_seeded() {
        for n in [2usize, 3, 10, 97] {
            let split = split_episodes(n, 0.2, 7).unwrap();
            let mut all: Vec<usize> =
                split.train.iter().chain(&split.validation).copied().collect();
            all.sort_unstable();
            assert_eq!(all, (0..n).collect::<Vec<_>>(), "n = {n}");
            assert!(!split.validation.is_empty() && !split.train.is_empty());
            assert_eq!(split, split_episodes(n, 0.2, 7).unwrap());
        }
        assert_ne!(split_episodes(97, 0.2, 7).unwrap(), split_episodes(97, 0.2, 8).unwrap());
        assert_eq!(split_episodes(10, 0.0, 1).unwrap().validation, Vec::<usize>::new());
        assert!(matches!(split_episodes(10, 1.0, 1), Err(TrainError::InvalidConfig { .. })));
        assert!(matches!(split_episodes(0, 0.2, 1), Err(TrainError::EmptyTrainingSet)));
    }
}
