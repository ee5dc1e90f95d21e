# yaml-language-server: $schema=../../schemas/material.schema.json
material: beer
name: "Beer (lager)"
aliases: ["lager"]
liquid:
  density_g_per_ml:
    value: 1.007
    source: "hypertextbook: beer density, 1.004 to 1.010; midpoint"
  viscosity_mpa_s:
    value: 1.5
    source: "estimate: 1.3 to 1.8 for lager at 20 C; dark beer 3.91 at 2 C to 1.01 at 90 C (Severa and Los 2008, doi:10.11118/actaun200856020303)"
  surface_tension_mn_per_m:
    value: 45.0
    source: "estimate: 40 to 50, alcohol and proteins lower it below water's"
  contact_angle_deg:
    value: 20.0
    source: "estimate: an aqueous liquid of lower surface tension wets glass at least as well as water (10 to 30 deg)"
notes: "Foams when poured; a thin foam layer damps sloshing."
