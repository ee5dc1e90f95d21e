# yaml-language-server: $schema=../../schemas/material.schema.json
material: peanuts
name: "Peanut kernels"
aliases: ["peanut", "peanut kernels"]
granular:
  bulk_density_g_per_ml:
    value: 0.64
    source: "estimate: 0.60 to 0.68"
  particle_mass_mean_g:
    value: 1.0
    source: "about 1.0 g per kernel"
  particle_mass_sd_g:
    value: 0.15
    source: "estimate: about 15% spread"
  particle_size_mm:
    value: 10.97
    source: "computed: geometric mean of 12.95 x 11.2 x 9.1 mm (CIGR Journal 4315)"
  static_repose_deg:
    value: 28.0
    source: "Davies 2009, RJASET 1(2):10"
  dynamic_repose_deg:
    value: 25.0
    source: "estimate: 3 degrees below the static angle (no source gives a dynamic angle; 2 to 5 below is typical)"
