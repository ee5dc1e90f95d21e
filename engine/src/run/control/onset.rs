//! Where the flow should start: the tilt at which the level surface of what is left in the
//! container reaches its lip, plus a granule's angle of repose (the pile turns with the
//! cup until it avalanches). The engine knows it from the container's shape and the
//! declared fill; the demonstrator guesses it, and the learned policy is given it, because
//! no observation before the flow says where the flow will begin.

use crate::language::profile::{ContainerProfile, MaterialKind, MaterialProfile};
use crate::run::sim_station::container_geometry;

/// The onset tilt with `remaining_g` of `material` in `container`, degrees.
pub fn flow_onset_tilt_deg(
    material: &MaterialProfile,
    container: &ContainerProfile,
    remaining_g: f64,
) -> f64 {
    let density = material.density_g_per_ml();
    let volume_ml = if density > 0.0 { remaining_g.max(0.0) / density } else { 0.0 };
    let level_deg = container_geometry(container).lip_table().onset_tilt_deg(volume_ml);
    match &material.kind {
        MaterialKind::Granular(g) => level_deg + g.static_repose_deg.value,
        MaterialKind::Liquid(_) => level_deg,
    }
}

/// Grams one avalanche lets go at the onset with `remaining_g` of a granule in `container`:
/// the bulk the pile's surface sheds as it runs from the static to the dynamic angle of
/// repose at the lip. None for a liquid. A wide container sheds more per degree.
pub fn avalanche_g(
    material: &MaterialProfile,
    container: &ContainerProfile,
    remaining_g: f64,
) -> Option<f64> {
    let MaterialKind::Granular(g) = &material.kind else { return None };
    let bulk = g.bulk_density_g_per_ml.value;
    if bulk <= 0.0 {
        return Some(0.0);
    }
    let table = container_geometry(container).lip_table();
    let level_deg = table.onset_tilt_deg(remaining_g.max(0.0) / bulk);
    let gap_deg = (g.static_repose_deg.value - g.dynamic_repose_deg.value).max(0.0);
    Some(bulk * (table.cap_ml(level_deg) - table.cap_ml(level_deg + gap_deg)).max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fuller_container_pours_sooner_and_granules_later_than_liquids() {
        let lib = crate::ProfileLibrary::builtin().unwrap();
        let a = lib.container("A").unwrap();
        let water = lib.material("water").unwrap();
        let coix = lib.material("coix").unwrap();
        let full = flow_onset_tilt_deg(water, a, 0.8 * a.capacity_ml);
        let low = flow_onset_tilt_deg(water, a, 0.3 * a.capacity_ml);
        assert!(0.0 < full && full < low && low < 120.0, "{full} {low}");
        let grains = coix.density_g_per_ml() * 0.3 * a.capacity_ml;
        assert!(flow_onset_tilt_deg(coix, a, grains) > low);
    }

    #[test]
    fn the_wide_bowl_lets_a_larger_avalanche_go_than_the_training_cup() {
        let lib = crate::ProfileLibrary::builtin().unwrap();
        let (a, e) = (lib.container("A").unwrap(), lib.container("E").unwrap());
        let coix = lib.material("coix").unwrap();
        let at_fill = |c: &ContainerProfile| {
            avalanche_g(coix, c, 0.75 * c.capacity_ml * coix.density_g_per_ml()).unwrap()
        };
        let (in_a, in_e) = (at_fill(a), at_fill(e));
        assert!(3.0 < in_a && in_a < 15.0, "{in_a}");
        assert!(in_e > 1.8 * in_a, "{in_e} {in_a}");
        assert_eq!(avalanche_g(lib.material("water").unwrap(), a, 100.0), None);
    }
}
