# yaml-language-server: $schema=../../schemas/material.schema.json
material: chocolate-candy
name: "Candy-coated chocolate"
aliases: ["candy-coated chocolate", "chocolate candies", "chocolate lentils"]
granular:
  bulk_density_g_per_ml:
    value: 1.0
    source: "estimate: particle density about 1.5 times random packing 0.68 (Donev et al., Science 303:990)"
  particle_mass_mean_g:
    value: 0.885
    source: "0.86 to 0.91 g per piece; midpoint"
  particle_mass_sd_g:
    value: 0.03
    source: "estimate: industrial pieces vary little"
  particle_size_mm:
    value: 10.53
    source: "computed: geometric mean of 13.5 x 13.5 x 6.4 mm"
  static_repose_deg:
    value: 27.5
    source: "estimate: 25 to 30 for smooth lentil shapes"
  dynamic_repose_deg:
    value: 24.5
    source: "estimate: 3 degrees below the static angle (no source gives a dynamic angle; 2 to 5 below is typical)"
