# yaml-language-server: $schema=../../schemas/container.schema.json
container: F
name: "Narrow-neck bottle"
aliases: ["bottle", "sauce bottle"]
# [height_mm, inner radius_mm] from the base to the lip
wall_profile_mm:
  - [0, 35]
  - [120, 35]
  - [150, 11]
  - [170, 11]
lip: {thickness_mm: 2.0, roundness_mm: 1.0}
opening_diameter_mm: 22
capacity_ml: 500
max_safe_tilt_deg: 150
grasp_offset_mm: [-37, 0, 70]
source: "estimate: a 500 ml sauce bottle, 70 mm body, 22 mm inner neck, 170 mm high"
notes: "The paper did not pour granules from it: its 22 mm neck jams anything coarser than about 4.4 mm (5 particle diameters)."
