# yaml-language-server: $schema=../../schemas/station.schema.json
# The built-in simulated station: `quama-dose run` uses it when no --station is given.
station: sim-default
description: >-
  Simulated xArm and 0.01 g lab balance with the six source containers A to F of the paper,
  each filled with one of the paper's materials.
arm:
  sim: {}
balance:
  sim: {profile: lab-0.01g}
vessel:
  name: V
  container: beaker-600
  capacity_g: 500
  empty_g: 110
  pose: [400, 0, 180, 0, 0, 0]
slots:
  A: {pose: [250, -250, 120, 0, 0, 0], container: A, contents: {material: water, fill_g: 250}}
  B: {pose: [250, -150, 120, 0, 0, 0], container: B, contents: {material: milk, fill_g: 300}}
  C: {pose: [250, -50, 120, 0, 0, 0], container: C, contents: {material: oil, fill_g: 400}}
  D: {pose: [250, 50, 120, 0, 0, 0], container: D, contents: {material: honey, fill_g: 500}}
  E: {pose: [250, 150, 120, 0, 0, 0], container: E, contents: {material: coix, fill_g: 150}}
  F: {pose: [250, 250, 120, 0, 0, 0], container: F, contents: {material: dark-soy-sauce, fill_g: 400}}
