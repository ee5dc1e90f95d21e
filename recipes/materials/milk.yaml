# yaml-language-server: $schema=../../schemas/material.schema.json
material: milk
name: "Whole milk"
aliases: ["whole milk", "cow's milk"]
liquid:
  density_g_per_ml:
    value: 1.03
    source: "Bakshi and Smith 1984, J Dairy Sci 67:1157 (milk products 0.99 to 1.035)"
  viscosity_mpa_s:
    value: 2.08
    source: "computed from Bakshi and Smith 1984 for 3.5% fat at 20 C (1.78 at 25 C)"
  surface_tension_mn_per_m:
    value: 52.4
    source: "doi:10.1017/s0022029900023098, computed for 20 C (scatter 2.1)"
  contact_angle_deg:
    value: 25.0
    source: "estimate: aqueous with fat and proteins that adsorb on glass; a little above water"
notes: "Newtonian at low shear."
