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
}
