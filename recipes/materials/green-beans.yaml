# yaml-language-server: $schema=../../schemas/material.schema.json
material: green-beans
name: "Green beans (mung)"
aliases: ["mung", "mung beans", "green bean"]
granular:
  bulk_density_g_per_ml:
    value: 0.81
    source: "estimate: 0.78 to 0.84 (split mung 0.83)"
  particle_mass_mean_g:
    value: 0.0485
    source: "Manoharan 2018, IJASR 8(6):71: 0.046 to 0.051 g; midpoint"
  particle_mass_sd_g:
    value: 0.004
    source: "estimate: about 8% spread"
  particle_size_mm:
    value: 3.9
    source: "mean diameter 3.75 to 4.12 mm, doi:10.18805/ajdfr.DR-1683"
  static_repose_deg:
    value: 27.6
    source: "25.9 to 29.4, doi:10.17577/IJERTV8IS070002; midpoint"
  dynamic_repose_deg:
    value: 24.6
    source: "estimate: 3 degrees below the static angle (no source gives a dynamic angle; 2 to 5 below is typical)"
