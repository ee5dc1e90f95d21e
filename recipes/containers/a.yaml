# yaml-language-server: $schema=../../schemas/container.schema.json
container: A
name: "Straight cup (the paper's training container)"
aliases: ["training cup", "cup a"]
# [height_mm, inner radius_mm] from the base to the lip
wall_profile_mm:
  - [0, 35]
  - [90, 35]
lip: {thickness_mm: 2.0, roundness_mm: 1.0}
opening_diameter_mm: 70
capacity_ml: 340
max_safe_tilt_deg: 120
grasp_offset_mm: [-37, 0, 60]
source: "estimate: the paper shows a plain straight cup; about 70 mm inner diameter and 90 mm high is a fair guess"
notes: "Profile volume 346 ml."
