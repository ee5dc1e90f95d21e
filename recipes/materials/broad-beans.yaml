# yaml-language-server: $schema=../../schemas/material.schema.json
material: broad-beans
name: "Dried broad beans"
aliases: ["fava beans", "faba beans", "broad bean"]
granular:
  bulk_density_g_per_ml:
    value: 0.608
    source: "Haciseferogullari 2003, J Food Eng 60:475"
  particle_mass_mean_g:
    value: 1.31
    source: "Haciseferogullari 2003, J Food Eng 60:475 (1000 seeds: 1349 g)"
  particle_mass_sd_g:
    value: 0.2
    source: "estimate: about 15% spread"
  particle_size_mm:
    value: 13.27
    source: "computed: geometric mean of 20.4 x 14.5 x 7.9 mm"
  static_repose_deg:
    value: 34.0
    source: "estimate: 30 to 38 (flat common beans 35 to 40)"
  dynamic_repose_deg:
    value: 31.0
    source: "estimate: 3 degrees below the static angle (no source gives a dynamic angle; 2 to 5 below is typical)"
