//! Synthetic pour-like demonstrations for the policy and trainer tests: the container
//! tilts (roll) until flow starts at a fill-dependent threshold, pours at a rate growing
//! with the tilt beyond it, eases off near the target and rights itself, as the paper's
//! demonstrations do. Seeded, so every test sees the same data.
#![allow(dead_code)]

use quama_models::demo::{Episode, Frame};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn pour_episode(target_g: f32, seed: u64) -> Episode {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let threshold_deg = 25.0 + rng.gen_range(-5.0..5.0f32);
    let gain = 0.10 + rng.gen_range(-0.02..0.02f32);
    let (mut roll, mut q, mut q_in_flight) = (0.0f32, 0.0f32, 0.0f32);
    let mut stopping = false;
    let mut frames = Vec::new();
    for i in 0..200 {
        let remaining = target_g - q - q_in_flight;
        if remaining < 0.08 * target_g {
            stopping = true;
        }
        let command = if stopping {
            (roll - 6.0).max(0.0)
        } else {
            let desired = threshold_deg + 4.0 + 12.0 * (remaining / target_g).clamp(0.0, 1.0);
            roll + (desired - roll).clamp(-3.0, 3.0)
        };
        let y_jitter = rng.gen_range(-0.2..0.2f32);
        frames.push(Frame {
            timestamp_s: i as f32 * 0.1,
            state: [300.0, y_jitter, 200.0, roll, 0.0, 0.0, q],
            environment_state: [q, target_g],
            action: [300.0, 0.0, 200.0, command, 0.0, 0.0],
            onset_tilt_deg: threshold_deg,
        });
        // First-order delay between tilt and what the balance reads.
        let flow = gain * (command - threshold_deg).max(0.0);
        q_in_flight += flow;
        let landed = 0.5 * q_in_flight;
        q_in_flight -= landed;
        q += landed + rng.gen_range(-0.01..0.01f32);
        roll = command;
        if stopping && roll == 0.0 && q_in_flight < 0.01 {
            break;
        }
    }
    Episode {
        task: format!("pour {target_g} g water from A"),
        material: "water".into(),
        container: "A".into(),
        target_g: f64::from(target_g),
        final_g: f64::from(q),
        fps: 10.0,
        seed,
        frames,
    }
}

/// `n` episodes over the paper's three training targets.
pub fn pour_episodes(n: usize, seed: u64) -> Vec<Episode> {
    (0..n).map(|i| pour_episode([10.0, 20.0, 30.0][i % 3], seed * 1000 + i as u64)).collect()
}
