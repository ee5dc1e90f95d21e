# yaml-language-server: $schema=../../schemas/container.schema.json
container: D
name: "Honey jar"
aliases: ["jar", "honey jar"]
# [height_mm, inner radius_mm] from the base to the lip
wall_profile_mm:
  - [0, 40]
  - [85, 40]
  - [95, 32]
  - [100, 32]
lip: {thickness_mm: 3.0, roundness_mm: 1.5}
opening_diameter_mm: 64
capacity_ml: 450
max_safe_tilt_deg: 125
grasp_offset_mm: [-43, 0, 45]
source: "estimate: a 450 ml glass jar, 80 mm body, 64 mm mouth, 100 mm high"
notes: "Profile volume 484 ml; the shoulder holds viscous liquid back at high tilt."
