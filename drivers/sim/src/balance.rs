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

use quama_station::scale::{ScaleReading, WeightStatus};

/// A balance's measuring behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BalanceModel {
    /// Readability: frames are rounded to multiples of this.
    pub resolution_g: f64,
    /// Frames per second.
    pub update_hz: f64,
    /// First-order lag of the weighing signal.
    pub time_constant_s: f64,
    /// Moving-average window of the balance's digital filter (0 for none). With it the
    /// step response is S-shaped and settles in finite time, as the captured balance does.
    pub filter_window_s: f64,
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
    /// Step-to-step spread of the lag: at each new load (the pan leaving a settled state)
    /// the time constant and the filter window are scaled by exp(spread z), z standard
    /// normal, as a real cell's response varies with where and how a load lands. 0 for none.
    #[serde(default)]
    pub lag_spread: f64,
}

/// Lag spread fitted to the A&D capture (`tests/sim_balance.rs`): the coefficient of
/// variation of the per-addition first-order time constants.
pub const CAPTURED_LAG_SPREAD: f64 = 0.12;

impl BalanceModel {
    /// A 0.01 g laboratory balance (2200 g), 10 frames/s, tau 0.16 s.
    pub fn lab_0_01g() -> Self {
        BalanceModel {
            resolution_g: 0.01,
            update_hz: 10.0,
            time_constant_s: 0.16,
            filter_window_s: 0.0,
            noise_sd_g: 0.004,
            noise_corr_s: 0.5,
            capacity_g: 2200.0,
            stable_band_g: 0.01,
            stable_window_s: 0.6,
            lag_spread: CAPTURED_LAG_SPREAD,
        }
    }

    /// A 0.1 g kitchen scale (5 kg), 5 frames/s, slower filter.
    pub fn kitchen_0_1g() -> Self {
        BalanceModel {
            resolution_g: 0.1,
            update_hz: 5.0,
            time_constant_s: 0.3,
            filter_window_s: 0.0,
            noise_sd_g: 0.04,
            noise_corr_s: 0.3,
            capacity_g: 5000.0,
            stable_band_g: 0.1,
            stable_window_s: 1.0,
            lag_spread: CAPTURED_LAG_SPREAD,
        }
    }

    /// The captured A&D analytical balance (0.1 mg, about 5.2 frames/s), fitted to
    /// reference/balance-step: a 0.45 s moving average after a 0.08 s lag fits the ten 5 g
    /// additions best (frame RMSE 56 mg over the rises, against 150 mg or more for any pure
    /// first-order lag); its equivalent first-order time constant is about 0.16 s, as the
    /// capture's own analysis reports. See `drivers/tests/sim_balance.rs`.
    pub fn and_0_1mg() -> Self {
        BalanceModel {
            resolution_g: 0.0001,
            update_hz: 5.2,
            time_constant_s: 0.08,
            filter_window_s: 0.45,
            noise_sd_g: 0.00015,
            noise_corr_s: 2.0,
            capacity_g: 220.0,
            stable_band_g: 0.0002,
            // The capture's flag needs about 0.58 s of agreeing frames, but its frames also
            // ring after the impact, which this model leaves out; 0.8 s matches its latency.
            stable_window_s: 0.8,
            lag_spread: CAPTURED_LAG_SPREAD,
        }
    }

    fn frame_period_s(&self) -> f64 {
        1.0 / self.update_hz.max(1e-3)
    }
}

/// The simulated balances a station file names (`balance: {sim: {profile: lab-0.01g}}`).
/// This table is the one home of their resolution and capacity: the plan's checks read
/// them from here, and the simulator weighs with the same models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub enum BalancePreset {
    /// Analytical balance, 0.001 g, 220 g.
    #[serde(rename = "lab-0.001g")]
    Lab0001g,
    /// Precision lab balance, 0.01 g, 2200 g (the paper's kind).
    #[serde(rename = "lab-0.01g")]
    Lab001g,
    /// Kitchen scale, 0.1 g, 5 kg.
    #[serde(rename = "kitchen-0.1g")]
    Kitchen01g,
    /// Kitchen scale, 1 g, 5 kg.
    #[serde(rename = "kitchen-1g")]
    Kitchen1g,
}

impl BalancePreset {
    pub const ALL: [BalancePreset; 4] = [
        BalancePreset::Lab0001g,
        BalancePreset::Lab001g,
        BalancePreset::Kitchen01g,
        BalancePreset::Kitchen1g,
    ];

    /// The name a station file uses.
    pub fn name(self) -> &'static str {
        match self {
            BalancePreset::Lab0001g => "lab-0.001g",
            BalancePreset::Lab001g => "lab-0.01g",
            BalancePreset::Kitchen01g => "kitchen-0.1g",
            BalancePreset::Kitchen1g => "kitchen-1g",
        }
    }

    /// The simulated balance of this preset.
    pub fn model(self) -> BalanceModel {
        let lab = BalanceModel::lab_0_01g();
        let kitchen = BalanceModel::kitchen_0_1g();
        match self {
            BalancePreset::Lab0001g => BalanceModel {
                resolution_g: 0.001,
                noise_sd_g: 0.0006,
                stable_band_g: 0.002,
                capacity_g: 220.0,
                ..lab
            },
            BalancePreset::Lab001g => lab,
            BalancePreset::Kitchen01g => kitchen,
            BalancePreset::Kitchen1g => BalanceModel {
                resolution_g: 1.0,
                noise_sd_g: 0.3,
                stable_band_g: 1.0,
                capacity_g: 5000.0,
                ..kitchen
            },
        }
    }

    pub fn resolution_g(self) -> f64 {
        self.model().resolution_g
    }

    pub fn capacity_g(self) -> f64 {
        self.model().capacity_g
    }
}

/// A running balance: its filter state, noise, zero and tare, and recent frames.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BalanceSim {
    model: BalanceModel,
    rng: ChaCha8Rng,
    time_s: f64,
    filtered_g: f64,
    /// Moving average: (duration, value) samples of the lagged signal, their weighted sum
    /// and total duration.
    window: VecDeque<(f64, f64)>,
    window_sum_g_s: f64,
    window_s: f64,
    noise_g: f64,
    zero_g: f64,
    tare_g: f64,
    next_frame_s: f64,
    /// Frames of the last stable window (and the latest), oldest first.
    frames: VecDeque<ScaleReading>,
    /// Sliding-window minimum and maximum of weighed frames: (time, grams).
    min_q: VecDeque<(f64, f64)>,
    max_q: VecDeque<(f64, f64)>,
    last_unweighed_s: f64,
    latest: ScaleReading,
    /// This load step's scale of the lag, and whether the cell has settled since the last
    /// draw (its own stream, so the noise does not change with the spread).
    #[serde(default = "one")]
    lag_factor: f64,
    #[serde(default)]
    settled: bool,
    #[serde(default = "lag_rng")]
    lag_rng: ChaCha8Rng,
}

fn one() -> f64 {
    1.0
}

fn lag_rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(0x1a9_5eed)
}

impl BalanceSim {
    /// A balance with an empty pan at time 0, zeroed.
    pub fn new(model: BalanceModel, seed: u64) -> Self {
        BalanceSim {
            model,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xba1a_4ce0),
            time_s: 0.0,
            filtered_g: 0.0,
            window: VecDeque::new(),
            window_sum_g_s: 0.0,
            window_s: 0.0,
            noise_g: 0.0,
            zero_g: 0.0,
            tare_g: 0.0,
            next_frame_s: model.frame_period_s(),
            frames: VecDeque::new(),
            min_q: VecDeque::new(),
            max_q: VecDeque::new(),
            last_unweighed_s: f64::MIN,
            latest: ScaleReading { time_s: 0.0, grams: 0.0, status: WeightStatus::Dynamic },
            lag_factor: 1.0,
            settled: true,
            lag_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x1a9_5eed),
        }
    }

    pub fn model(&self) -> &BalanceModel {
        &self.model
    }

    /// The present step's scale of the time constant and filter window.
    pub fn lag_factor(&self) -> f64 {
        self.lag_factor
    }

    fn filter_window_s(&self) -> f64 {
        self.model.filter_window_s * self.lag_factor
    }

    /// A new load step (the load leaves a settled cell by more than ten readability steps)
    /// draws the lag's scale; the cell counts as settled again within two steps.
    fn draw_lag(&mut self, pan_load_g: f64) {
        if self.model.lag_spread <= 0.0 {
            return;
        }
        let gap = (pan_load_g - self.filtered_g).abs();
        let quiet = 10.0 * self.model.resolution_g.max(1e-6);
        if self.settled && gap > quiet {
            let z: f64 = StandardNormal.sample(&mut self.lag_rng);
            self.lag_factor = (self.model.lag_spread * z).clamp(-3.0, 3.0).exp();
            self.settled = false;
        } else if !self.settled && gap < 0.2 * quiet {
            self.settled = true;
        }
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
        self.draw_lag(pan_load_g);
        let tau = (self.model.time_constant_s * self.lag_factor).max(1e-6);
        self.filtered_g += (pan_load_g - self.filtered_g) * (1.0 - (-dt_s / tau).exp());
        self.push_window(dt_s);
        self.time_s += dt_s;
        while self.time_s + 1e-12 >= self.next_frame_s {
            self.emit_frame();
            self.next_frame_s += self.model.frame_period_s();
        }
    }

    fn push_window(&mut self, dt_s: f64) {
        let width = self.filter_window_s();
        if width <= 0.0 {
            return;
        }
        self.window.push_back((dt_s, self.filtered_g));
        self.window_sum_g_s += dt_s * self.filtered_g;
        self.window_s += dt_s;
        while let Some(&(d, v)) = self.window.front() {
            if self.window_s - d < width - 1e-12 {
                break;
            }
            self.window.pop_front();
            self.window_sum_g_s -= d * v;
            self.window_s -= d;
        }
    }

    /// The filter output: the moving average of the lagged signal, or the lagged signal.
    /// Before the window has filled, the empty part counts as the starting (zero) load.
    fn signal_g(&self) -> f64 {
        let width = self.filter_window_s();
        if width <= 0.0 {
            self.filtered_g
        } else {
            self.window_sum_g_s / width.max(self.window_s)
        }
    }

    fn emit_frame(&mut self) {
        let m = self.model;
        let rho = (-m.frame_period_s() / m.noise_corr_s.max(1e-6)).exp();
        let z: f64 = StandardNormal.sample(&mut self.rng);
        self.noise_g = rho * self.noise_g + (1.0 - rho * rho).sqrt() * m.noise_sd_g * z;
        let gross = self.signal_g() + self.noise_g - self.zero_g;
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

    /// Stable: the frames inside the window span it, all carry a weight, and agree within
    /// the band. Sliding minimum and maximum queues keep this O(1) per frame.
    fn window_is_stable(&mut self) -> bool {
        let m = self.model;
        let start = self.time_s - m.stable_window_s - 1e-9;
        let Some(frame) = self.frames.back().copied() else { return false };
        if frame.has_weight() {
            while self.min_q.back().is_some_and(|f| f.1 >= frame.grams) {
                self.min_q.pop_back();
            }
            self.min_q.push_back((frame.time_s, frame.grams));
            while self.max_q.back().is_some_and(|f| f.1 <= frame.grams) {
                self.max_q.pop_back();
            }
            self.max_q.push_back((frame.time_s, frame.grams));
        } else {
            self.last_unweighed_s = frame.time_s;
            self.min_q.clear();
            self.max_q.clear();
        }
        for q in [&mut self.min_q, &mut self.max_q] {
            while q.front().is_some_and(|f| f.0 < start) {
                q.pop_front();
            }
        }
        let covered =
            self.frames.front().is_some_and(|f| f.time_s < start) && self.last_unweighed_s < start;
        let (Some(lo), Some(hi)) = (self.min_q.front(), self.max_q.front()) else { return false };
        covered && hi.1 - lo.1 <= m.stable_band_g + m.resolution_g * 1e-3
    }

    /// The latest frame sent at or before `t_s` (the newest if `t_s` is later).
    pub fn reading(&self, t_s: f64) -> ScaleReading {
        self.frames.iter().rev().find(|f| f.time_s <= t_s + 1e-12).copied().unwrap_or(self.latest)
    }

    /// The newest frame.
    pub fn latest(&self) -> ScaleReading {
        self.latest
    }

    /// The tare in use: grams subtracted from the gross load (0 without one).
    pub fn tare_g(&self) -> f64 {
        self.tare_g
    }

    /// The load the cell senses now, grams above the power-on zero (noise included).
    pub fn cell_load_g(&self) -> f64 {
        self.signal_g() + self.noise_g
    }

    /// Drops the tare: net readings become gross again.
    pub fn clear_tare(&mut self) {
        self.shift_frames(-self.tare_g);
        self.tare_g = 0.0;
    }

    /// Tare: the present gross load becomes the zero of net readings.
    pub fn tare(&mut self) {
        let new_tare = self.signal_g() + self.noise_g - self.zero_g;
        self.shift_frames(new_tare - self.tare_g);
        self.tare_g = new_tare;
    }

    /// Zero: clears the tare; the present load (normally the empty pan) reads zero.
    pub fn zero(&mut self) {
        let new_zero = self.signal_g() + self.noise_g;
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
        for f in self.min_q.iter_mut().chain(self.max_q.iter_mut()) {
            f.1 = ((f.1 - delta_g) / res).round() * res;
        }
        self.latest.grams = ((self.latest.grams - delta_g) / res).round() * res;
    }
}
