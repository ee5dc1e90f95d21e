# yaml-language-server: $schema=../../schemas/material.schema.json
material: red-beans
name: "Red beans (adzuki)"
aliases: ["adzuki", "adzuki beans", "red bean"]
granular:
  bulk_density_g_per_ml:
    value: 0.81
    source: "estimate: 0.78 to 0.85"
  particle_mass_mean_g:
    value: 0.12
    source: "Wikipedia: Adzuki bean, 0.05 to 0.20 g; midpoint"
  particle_mass_sd_g:
    value: 0.035
    source: "estimate: a quarter of the reported range"
  particle_size_mm:
    value: 5.68
    source: "computed: geometric mean of 7.05 x 5.15 x 5.05 mm, midpoints of 5.0-9.1 x 4.0-6.3 x 4.1-6.0 mm"
  static_repose_deg:
    value: 27.0
    source: "estimate: 24 to 30 (black-eyed pea 21 to 28, doi:10.3923/pjbs.2006.1799.1806)"
  dynamic_repose_deg:
    value: 24.0
    source: "estimate: 3 degrees below the static angle (no source gives a dynamic angle; 2 to 5 below is typical)"
