# yaml-language-server: $schema=../../schemas/material.schema.json
material: water
name: "Water"
aliases: ["tap water", "h2o"]
liquid:
  density_g_per_ml:
    value: 0.9982
    source: "LSBU water data, 20 C (0.9970 at 25 C)"
  viscosity_mpa_s:
    value: 1.002
    source: "IAPWS, 20 C (0.890 at 25 C)"
  surface_tension_mn_per_m:
    value: 72.7
    source: "IAPWS R1-76(2014), computed for 20 C"
  contact_angle_deg:
    value: 20.0
    source: "estimate: water on clean glass 10 to 30 deg (reference LOW_FLOW_PHYSICS.md; 70 to 90 on plastics); middle taken"
notes: "Capillary length 2.7 mm. The paper's training liquid."
