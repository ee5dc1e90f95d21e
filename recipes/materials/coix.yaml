# yaml-language-server: $schema=../../schemas/material.schema.json
material: coix
name: "Job's tears (coix)"
aliases: ["job's tears", "jobs tears", "adlay"]
granular:
  bulk_density_g_per_ml:
    value: 0.75
    source: "estimate: 0.70 to 0.80 for cereal grains of this shape"
  particle_mass_mean_g:
    value: 0.084
    source: "0.082 to 0.086 g per grain (weak source)"
  particle_mass_sd_g:
    value: 0.008
    source: "estimate: about 10% spread of a natural seed mass"
  particle_size_mm:
    value: 4.85
    source: "computed: geometric mean of 6.5 x 5 x 3.5 mm, midpoints of 5-8 x 4-6 x 3-4 mm"
  static_repose_deg:
    value: 30.0
    source: "estimate: 28 to 33 (pearl barley internal friction angle 31.7)"
  dynamic_repose_deg:
    value: 27.0
    source: "estimate: 3 degrees below the static angle (no source gives a dynamic angle; 2 to 5 below is typical)"
notes: "The paper's training granule."
