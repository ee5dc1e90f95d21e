# yaml-language-server: $schema=../../schemas/station.schema.json
# The hardware path without hardware (README, "Hardware stations"): `quama-dose sim-xarm` on
# its default address and `quama-dose sim-balance --tcp 127.0.0.1:18601`, each a separate
# process speaking the real protocol. The vessel and slot A are the built-in station's, as
# sim-xarm's world has them; the operator has "loaded" container A (held: A).
station: wire
arm:
  xarm:
    address: "127.0.0.1:18502"
    speed_mm_s: 200
    accel_mm_s2: 2000
    tool_offset_mm: [0, 0, 0]
    held: A
balance:
  mtsics:
    tcp: "127.0.0.1:18601"
    resolution_g: 0.01
    capacity_g: 2200
vessel:
  container: beaker-600
  capacity_g: 500
  empty_g: 110
  pose: [400, 0, 180, 0, 0, 0]
slots:
  A: {pose: [250, -250, 120, 0, 0, 0], container: A, contents: {material: water, fill_g: 250}}
