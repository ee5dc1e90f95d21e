//! Time budgets: how long the pouring phase of one pour may last before the executor rights
//! the container and ends the step with its error (outcome `budget_reached`).
//!
//! A pour's budget is, in order: its own (`pour 20 g water from A in 15 s`,
//! `time_limit: 15 s`), the station file's `pour_time_limit_s`, or the protocol rule
//! [`default_time_limit_s`], which the evaluation protocol uses too.
//!
//! The rule is a careful person's pace at the bench. Pouring from a cup onto a balance
//! one watches, a person spends about 3 s tipping the cup until the surface reaches the lip,
//! pours the bulk at about 4 g/s (faster splashes or gushes past the target; slower is a
//! trickle nobody keeps up), then 4 to 5 s easing the last gram in while the display, which
//! lags by half a second to a second, catches up. That is 3 + 30/4 + 4.5 = 15 s for 30 g,
//! and less than 15 s for smaller amounts, where the tipping and the careful finish cost the
//! same and only the bulk is shorter: 15 s covers every target up to 30 g. Above it only
//! the bulk grows, at 4 g/s: 0.25 s a gram. The safety monitor's hard limit stays above the
//! budget ([`hard_time_limit_s`]).

/// Budget of any pour up to [`BASE_UP_TO_G`], seconds.
pub const BASE_TIME_LIMIT_S: f64 = 15.0;
/// Largest target the base budget covers, grams.
pub const BASE_UP_TO_G: f64 = 30.0;
/// Budget added for each gram above [`BASE_UP_TO_G`], seconds (a 4 g/s bulk pour).
pub const TIME_PER_G_ABOVE_S: f64 = 0.25;
/// The longest budget a recipe or station may give one pour, seconds.
pub const MAX_TIME_LIMIT_S: f64 = 600.0;
/// How far the safety monitor's hard limit stands above a budget, seconds: the budget is
/// enforced at the executor's next tick, so the monitor only fires if that fails.
pub const HARD_LIMIT_MARGIN_S: f64 = 5.0;

/// The protocol's budget of a pour of `target_g`: 15 s up to 30 g, plus 0.25 s a gram above.
pub fn default_time_limit_s(target_g: f64) -> f64 {
    BASE_TIME_LIMIT_S + TIME_PER_G_ABOVE_S * (target_g - BASE_UP_TO_G).max(0.0)
}

/// The safety monitor's hard limit for a pour with this budget: the executor's configured
/// `max_pour_s`, or the budget plus a margin when the budget is longer.
pub fn hard_time_limit_s(budget_s: f64, max_pour_s: f64) -> f64 {
    max_pour_s.max(budget_s + HARD_LIMIT_MARGIN_S)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule_is_flat_to_30_g_then_a_quarter_second_a_gram() {
        assert_eq!(default_time_limit_s(0.5), 15.0);
        assert_eq!(default_time_limit_s(30.0), 15.0);
        assert_eq!(default_time_limit_s(70.0), 25.0);
    }

    #[test]
    fn the_hard_limit_stays_above_the_budget() {
        assert_eq!(hard_time_limit_s(15.0, 60.0), 60.0);
        assert_eq!(hard_time_limit_s(100.0, 60.0), 105.0);
    }
}
