# yaml-language-server: $schema=../../schemas/container.schema.json
container: beaker-600
name: "600 ml laboratory beaker (receiving vessel)"
aliases: ["beaker"]
# [height_mm, inner radius_mm] from the base to the lip
wall_profile_mm:
  - [0, 45]
  - [120, 45]
lip: {thickness_mm: 1.5, roundness_mm: 0.75}
spout: {width_mm: 10, depth_mm: 3}
opening_diameter_mm: 90
capacity_ml: 600
max_safe_tilt_deg: 90
grasp_offset_mm: [-47, 0, 60]
source: "estimate: a borosilicate low-form 600 ml beaker, about 90 mm inner diameter and 120 mm high"
