//! A content hash of a set of episodes, for model cards: it names the training data
//! independently of how it was stored (file layout, compression, parquet version), so a
//! dataset re-written or read back hashes the same.

use sha2::{Digest, Sha256};

use crate::demo::Episode;

/// Versions the encoding below; changing the encoding must change this.
const DOMAIN: &[u8] = b"quama-dose episodes v1\0";

/// SHA-256 (lowercase hex) over the episodes in order: every field, numbers as their
/// little-endian IEEE bits, strings and lists length-prefixed (u64 LE) so that no two
/// different datasets share an encoding.
pub fn dataset_hash(episodes: &[Episode]) -> String {
    let mut h = Sha256::new();
    h.update(DOMAIN);
    h.update((episodes.len() as u64).to_le_bytes());
    let text = |h: &mut Sha256, s: &str| {
        h.update((s.len() as u64).to_le_bytes());
        h.update(s.as_bytes());
    };
    for ep in episodes {
        text(&mut h, &ep.task);
        text(&mut h, &ep.material);
        text(&mut h, &ep.container);
        h.update(ep.target_g.to_bits().to_le_bytes());
        h.update(ep.final_g.to_bits().to_le_bytes());
        h.update(ep.fps.to_bits().to_le_bytes());
        h.update(ep.seed.to_le_bytes());
        h.update((ep.frames.len() as u64).to_le_bytes());
        for f in &ep.frames {
            h.update(f.timestamp_s.to_bits().to_le_bytes());
            for v in f.state.iter().chain(&f.environment_state).chain(&f.action) {
                h.update(v.to_bits().to_le_bytes());
            }
        }
    }
    hex::encode(h.finalize())
}
