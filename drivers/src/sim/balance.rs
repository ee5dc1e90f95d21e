//! The simulated balance: what a weighing cell and its firmware make of the load on the pan.
//!
//! [`BalanceSim`] turns a pan load (grams-force, including stream impact) into the frames a
//! real balance sends: a first-order lag (the load cell and its digital filter), correlated
//! noise (slow drift, as the captured A&D balance shows rather than white noise), frames at a
//! fixed update rate, rounding to the readability, a stable flag computed as balances do (the
//! frames of the last window agree within a band), zero and tare, and overload above the
//! capacity. It is stepped in virtual time by its owner, so it can run inside the simulated
//! station or alone behind a protocol server fed a pan-load number.
//!
//! The presets' constants and how `and_0_1mg` was fitted to the real capture are in
//! `drivers/tests/sim_balance.rs`.

use std::collections::VecDeque;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::scale::{ScaleReading, WeightStatus};

/// A balance's measuring behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BalanceModel {
    /// Readability: frames are rounded to multiples of this.
    pub resolution_g: f64,
    /// Frames per second.
    pub update_hz: f64,
    /// First-order lag of the weighing signal.
    pub time_constant_s: f64,
    /// Standard deviation of the (correlated) noise.
    pub noise_sd_g: f64,
    /// Correlation time of the noise: large values make it a slow drift.
    pub noise_corr_s: f64,
    /// Largest gross load that gives a weight; above it (plus 9 digits) the balance reads
    /// overload.
    pub capacity_g: f64,
    /// Frames of the last `stable_window_s` must lie within this band (max - min) for the
    /// stable flag.
    pub stable_band_g: f64,
    pub stable_window_s: f64,
}

impl BalanceModel {
    /// A 0.01 g laboratory balance (2200 g), 10 frames/s, tau 0.16 s.
    pub fn lab_0_01g() -> Self {
        BalanceModel {
            resolution_g: 0.01,
            update_hz: 10.0,
            time_constant_s: 0.16,
            noise_sd_g: 0.004,
            noise_corr_s: 0.5,
            capacity_g: 2200.0,
            stable_band_g: 0.01,
            stable_window_s: 0.6,
        }
    }

    /// A 0.1 g kitchen scale (5 kg), 5 frames/s, slower filter.
    pub fn kitchen_0_1g() -> Self {
        BalanceModel {
            resolution_g: 0.1,
            update_hz: 5.0,
            time_constant_s: 0.3,
            noise_sd_g: 0.04,
            noise_corr_s: 0.3,
            capacity_g: 5000.0,
            stable_band_g: 0.1,
            stable_window_s: 1.0,
        }
    }

    /// The captured A&D analytical balance (0.1 mg, about 5.2 frames/s), fitted to
    /// reference/balance-step (see `drivers/tests/sim_balance.rs` for the fit).
    pub fn and_0_1mg() -> Self {
        BalanceModel {
            resolution_g: 0.0001,
            update_hz: 5.2,
            time_constant_s: 0.16,
            noise_sd_g: 0.00015,
            noise_corr_s: 2.0,
            capacity_g: 220.0,
            stable_band_g: 0.0002,
            stable_window_s: 0.58,
        }
    }

    fn frame_period_s(&self) -> f64 {
        1.0 / self.update_hz.max(1e-3)
    }
}

/// A running balance: its filter state, noise, zero and tare, and recent frames.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BalanceSim {
    model: BalanceModel,
    rng: ChaCha8Rng,
    time_s: f64,
    filtered_g: f64,
    noise_g: f64,
    zero_g: f64,
    tare_g: f64,
    next_frame_s: f64,
    /// Frames of the last stable window (and the latest), oldest first.
    frames: VecDeque<ScaleReading>,
    latest: ScaleReading,
}

impl BalanceSim {
    /// A balance with an empty pan at time 0, zeroed.
    pub fn new(model: BalanceModel, seed: u64) -> Self {
        BalanceSim {
            model,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xba1a_4ce0),
            time_s: 0.0,
            filtered_g: 0.0,
            noise_g: 0.0,
            zero_g: 0.0,
            tare_g: 0.0,
            next_frame_s: model.frame_period_s(),
            frames: VecDeque::new(),
            latest: ScaleReading { time_s: 0.0, grams: 0.0, status: WeightStatus::Dynamic },
        }
    }

    pub fn model(&self) -> &BalanceModel {
        &self.model
    }

    /// The balance's own time (the sum of the steps it was given).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Advances by `dt_s` with `pan_load_g` (grams-force: mass on the pan plus any impact)
    /// held over the step; emits a frame whenever one falls due.
    pub fn step(&mut self, dt_s: f64, pan_load_g: f64) {
        if dt_s.is_nan() || dt_s <= 0.0 {
            return;
        }
        let tau = self.model.time_constant_s.max(1e-6);
        self.filtered_g += (pan_load_g - self.filtered_g) * (1.0 - (-dt_s / tau).exp());
        self.time_s += dt_s;
        while self.time_s + 1e-12 >= self.next_frame_s {
            self.emit_frame();
            self.next_frame_s += self.model.frame_period_s();
        }
    }

    fn emit_frame(&mut self) {
        let m = self.model;
        let rho = (-m.frame_period_s() / m.noise_corr_s.max(1e-6)).exp();
        let z: f64 = StandardNormal.sample(&mut self.rng);
        self.noise_g = rho * self.noise_g + (1.0 - rho * rho).sqrt() * m.noise_sd_g * z;
        let gross = self.filtered_g + self.noise_g - self.zero_g;
        let net = gross - self.tare_g;
        let res = m.resolution_g.max(1e-12);
        let grams = (net / res).round() * res;
        let mut status = if gross > m.capacity_g + 9.0 * res {
            WeightStatus::Overload
        } else if gross < -0.02 * m.capacity_g {
            WeightStatus::Underload
        } else {
            WeightStatus::Dynamic
        };
        let frame = ScaleReading { time_s: self.time_s, grams, status };
        self.frames.push_back(frame);
        let window = m.stable_window_s;
        while self.frames.len() > 2 && self.frames[1].time_s < self.time_s - window - 1e-9 {
            self.frames.pop_front();
        }
        if status == WeightStatus::Dynamic && self.window_is_stable() {
            status = WeightStatus::Stable;
        }
        self.latest = ScaleReading { status, ..frame };
        if let Some(last) = self.frames.back_mut() {
            last.status = status;
        }
    }

    /// Stable: the frames inside the window span it and agree within the band.
    fn window_is_stable(&self) -> bool {
        let m = self.model;
        let in_window: Vec<&ScaleReading> = self
            .frames
            .iter()
            .filter(|f| f.time_s >= self.time_s - m.stable_window_s - 1e-9)
            .collect();
        let covered =
            self.frames.front().is_some_and(|f| f.time_s < self.time_s - m.stable_window_s - 1e-9)
                || in_window
                    .first()
                    .is_some_and(|f| self.time_s - f.time_s >= m.stable_window_s - 1e-9);
        if !covered || in_window.len() < 2 || in_window.iter().any(|f| !f.has_weight()) {
            return false;
        }
        let (lo, hi) = in_window.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), f| {
            (lo.min(f.grams), hi.max(f.grams))
        });
        hi - lo <= m.stable_band_g + m.resolution_g * 1e-3
    }

    /// The latest frame sent at or before `t_s` (the newest if `t_s` is later).
    pub fn reading(&self, t_s: f64) -> ScaleReading {
        self.frames.iter().rev().find(|f| f.time_s <= t_s + 1e-12).copied().unwrap_or(self.latest)
    }

    /// The newest frame.
    pub fn latest(&self) -> ScaleReading {
        self.latest
    }

    /// Tare: the present gross load becomes the zero of net readings.
    pub fn tare(&mut self) {
        let new_tare = self.filtered_g + self.noise_g - self.zero_g;
        self.shift_frames(new_tare - self.tare_g);
        self.tare_g = new_tare;
    }

    /// Zero: clears the tare; the present load (normally the empty pan) reads zero.
    pub fn zero(&mut self) {
        let new_zero = self.filtered_g + self.noise_g;
        self.shift_frames(new_zero - self.zero_g + self.tare_g);
        self.zero_g = new_zero;
        self.tare_g = 0.0;
    }

    /// Moves recent frames by a tare change so the stable flag survives a tare, as on a
    /// real balance.
    fn shift_frames(&mut self, delta_g: f64) {
        let res = self.model.resolution_g.max(1e-12);
        for f in self.frames.iter_mut() {
            f.grams = ((f.grams - delta_g) / res).round() * res;
        }
        self.latest.grams = ((self.latest.grams - delta_g) / res).round() * res;
    }
}
