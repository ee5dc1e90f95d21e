# yaml-language-server: $schema=../../schemas/material.schema.json
material: almonds
name: "Almonds"
aliases: ["almond"]
granular:
  bulk_density_g_per_ml:
    value: 0.535
    source: "0.475 to 0.595 (0.604 loose); midpoint"
  particle_mass_mean_g:
    value: 1.0
    source: "estimate: between 0.69 g (a Turkish variety, Aydin 2003, J Food Eng 60:315) and 1.2 to 1.3 g (Nonpareil)"
  particle_mass_sd_g:
    value: 0.2
    source: "estimate: varieties and sizes mix"
  particle_size_mm:
    value: 12.47
    source: "computed: geometric mean of 21.2 x 14.3 x 6.4 mm"
  static_repose_deg:
    value: 22.0
    source: "16 to 28 reported; midpoint"
  dynamic_repose_deg:
    value: 19.0
    source: "estimate: 3 degrees below the static angle (no source gives a dynamic angle; 2 to 5 below is typical)"
