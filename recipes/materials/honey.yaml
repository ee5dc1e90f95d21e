# yaml-language-server: $schema=../../schemas/material.schema.json
material: honey
name: "Honey"
aliases: ["clover honey"]
liquid:
  density_g_per_ml:
    value: 1.42
    source: "1.417 to 1.423 at 20 C for 18 to 15% water (Wikipedia: Honey); overall 1.36 to 1.45"
  viscosity_mpa_s:
    value: 19000.0
    source: "clover honey with 16% water: 19 Pa s at 20 C (60 Pa s at 14 C, 6.5 Pa s at 30 C)"
  surface_tension_mn_per_m:
    value: 55.0
    source: "Wikipedia: Honey, 50 to 60"
  contact_angle_deg:
    value: 40.0
    source: "estimate: a concentrated sugar solution on glass, 30 to 50 deg (sugar raises it above water)"
notes: "Viscosity falls 10 to 19% per degree C near room temperature; 1% water is worth about 3.5 C."
