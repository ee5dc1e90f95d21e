# yaml-language-server: $schema=../../schemas/container.schema.json
container: E
name: "Wide bowl"
aliases: ["bowl"]
# [height_mm, inner radius_mm] from the base to the lip
wall_profile_mm:
  - [0, 30]
  - [60, 60]
lip: {thickness_mm: 3.0, roundness_mm: 1.5}
opening_diameter_mm: 120
capacity_ml: 380
max_safe_tilt_deg: 100
grasp_offset_mm: [-62, 0, 40]
source: "estimate: a small cereal bowl, 60 mm base, 120 mm rim, 60 mm deep"
notes: "Profile volume 396 ml; wide and shallow, good for granules."
