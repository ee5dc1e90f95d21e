# yaml-language-server: $schema=../schemas/recipe.schema.json
recipe: water calibration series
description: >-
  Laboratory check of the pouring station: three water pours of 10, 20 and 30 g, each within
  0.05 g, taring in between and waiting for the balance to settle.
steps:
  - pour 10 g water from A within 0.05 g
  - wait 5 s
  - tare
  - pour 20 g water from A within 0.05 g
  - wait 5 s
  - tare
  - pour 30 g water from A within 0.05 g
  - wait 5 s
