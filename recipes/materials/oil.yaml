# yaml-language-server: $schema=../../schemas/material.schema.json
material: oil
name: "Vegetable oil (soybean)"
aliases: ["soybean oil", "vegetable oil", "cooking oil", "olive oil"]
liquid:
  density_g_per_ml:
    value: 0.919
    source: "Merck Index, soybean oil 0.916 to 0.922 at 25 C; midpoint"
  viscosity_mpa_s:
    value: 63.0
    source: "interpolated from 50.1 mPa s at 25 C and 99.7 at 10 C (soybean oil)"
  surface_tension_mn_per_m:
    value: 32.5
    source: "estimate: 31 to 34 for vegetable oils"
  contact_angle_deg:
    value: 15.0
    source: "estimate: vegetable oils (31 to 34 mN/m) spread on glass; 10 to 20 deg"
notes: "Peanut and olive oil are treated as this profile (estimate: same order of density and viscosity)."
