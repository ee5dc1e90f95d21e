# yaml-language-server: $schema=../../schemas/container.schema.json
container: C
name: "Measuring jug with spout"
aliases: ["jug", "measuring jug"]
# [height_mm, inner radius_mm] from the base to the lip
wall_profile_mm:
  - [0, 45]
  - [110, 45]
lip: {thickness_mm: 2.5, roundness_mm: 1.25}
spout: {width_mm: 15, depth_mm: 5}
opening_diameter_mm: 90
capacity_ml: 650
max_safe_tilt_deg: 110
grasp_offset_mm: [-50, 0, 60]
source: "estimate: a 650 ml kitchen measuring jug, 90 mm inner diameter, 110 mm high, 15 mm spout"
notes: "Profile volume 700 ml; the spout narrows and steadies the stream."
