//! Synthetic demonstrations for the dataset tests: deterministic, several tasks, materials
//! and containers, uneven lengths, and values that only survive a bit-exact round trip
//! (negative zero, subnormals, seeds past `i64::MAX`, jittered frame times).

#![allow(dead_code)]

use quama_models::demo::{Episode, Frame};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const FPS_HZ: u32 = 10;

const TASKS: [(&str, &str, &str); 3] = [
    ("pour 20 g water from A", "water", "A"),
    ("pour 5 g oil from B", "oil", "B"),
    ("pour 12.5 g syrup from C", "syrup", "C"),
];

/// `count` episodes of about `frames` frames (±25 %).
pub fn episodes(count: usize, frames: usize, seed: u64) -> Vec<Episode> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|i| {
            let (task, material, container) = TASKS[i % TASKS.len()];
            let target_g: f64 = [20.0, 5.0, 12.5][i % TASKS.len()];
            let n = frames * 3 / 4 + rng.gen_range(0..=frames / 2);
            let mut q = 0.0f32;
            let frames = (0..n)
                .map(|k| {
                    q += rng.gen_range(0.0..0.2f32);
                    let pose = [
                        300.0 + rng.gen_range(-5.0..5.0f32),
                        rng.gen_range(-50.0..50.0f32),
                        200.0 + rng.gen_range(-2.0..2.0f32),
                        rng.gen_range(0.0..90.0f32),
                        -0.0,
                        f32::MIN_POSITIVE / 4.0,
                    ];
                    let jitter_s = rng.gen_range(-0.002..0.002f32);
                    Frame {
                        timestamp_s: (k as f32 / FPS_HZ as f32 + jitter_s).max(0.0),
                        state: [pose[0], pose[1], pose[2], pose[3], pose[4], pose[5], q],
                        environment_state: [q, target_g as f32],
                        action: [
                            pose[0] + 0.5,
                            pose[1],
                            pose[2],
                            pose[3] + rng.gen_range(0.0..1.0f32),
                            0.0,
                            0.0,
                        ],
                        onset_tilt_deg: 30.0 + rng.gen_range(0.0..1.0f32),
                    }
                })
                .collect();
            Episode {
                task: task.into(),
                material: material.into(),
                container: container.into(),
                target_g,
                final_g: f64::from(q) + rng.gen_range(-0.3..0.3),
                fps: f64::from(FPS_HZ),
                seed: if i == 1 { u64::MAX - 7 } else { rng.gen() },
                frames,
            }
        })
        .collect()
}
