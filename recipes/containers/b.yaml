# yaml-language-server: $schema=../../schemas/container.schema.json
container: B
name: "Tapered drinking glass"
aliases: ["glass", "tumbler"]
# [height_mm, inner radius_mm] from the base to the lip
wall_profile_mm:
  - [0, 30]
  - [100, 40]
lip: {thickness_mm: 1.5, roundness_mm: 0.75}
opening_diameter_mm: 80
capacity_ml: 380
max_safe_tilt_deg: 120
grasp_offset_mm: [-37, 0, 55]
source: "estimate: a common 350 to 400 ml tumbler, 60 mm base, 80 mm rim, 100 mm high"
notes: "Profile volume 387 ml."
