# yaml-language-server: $schema=../../schemas/material.schema.json
material: dark-soy-sauce
name: "Dark soy sauce"
aliases: ["soy sauce", "dark soy", "soy"]
liquid:
  density_g_per_ml:
    value: 1.22
    source: "dark soy 1.20 to 1.25 (weak sources); shoyu 1.193 at 20 C, doi:10.15027/23432"
  viscosity_mpa_s:
    value: 10.0
    source: "estimate: 5 to 20 for dark soy (caramel, sugar); shoyu 4.2 mPa s at 20 C, Newtonian"
  surface_tension_mn_per_m:
    value: 45.0
    source: "estimate: about 45 (salt raises, proteins lower the value of water)"
  contact_angle_deg:
    value: 25.0
    source: "estimate: an aqueous salt and sugar solution; a little above water"
