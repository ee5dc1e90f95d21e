# yaml-language-server: $schema=../../schemas/material.schema.json
material: glycerol
name: "Glycerol"
aliases: ["glycerin", "glycerine"]
liquid:
  density_g_per_ml:
    value: 1.26
    source: "doi:10.1007/s00348-018-2527-y"
  viscosity_mpa_s:
    value: 1414.0
    source: "Cheng 2008, Ind Eng Chem Res 47:3285, computed for anhydrous glycerol at 20 C (906 at 25 C; 1% water gives about 1137)"
  surface_tension_mn_per_m:
    value: 63.4
    source: "weak source (single web value); estimate range 62 to 64"
  contact_angle_deg:
    value: 30.0
    source: "estimate: glycerol on clean glass about 20 to 40 deg (polar, wets glass, less than water)"
notes: "Hygroscopic: absorbed water lowers the viscosity quickly."
