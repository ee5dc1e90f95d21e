# yaml-language-server: $schema=../schemas/recipe.schema.json
recipe: viscosity ladder
description: >-
  Laboratory series over four decades of viscosity (water 1, milk 2, soy sauce about 10,
  oil 63, honey 19000 mPa s): 10 g of each within 0.1 g, with drain-down waits for the
  viscous ones.
steps:
  - pour 10 g water from A within 0.1 g
  - tare
  - pour 10 g milk from B within 0.1 g
  - tare
  - pour 10 g dark-soy-sauce from F within 0.1 g
  - tare
  - pour 10 g oil from C within 0.1 g
  - wait 5 s
  - tare
  - pour: 10 g
    material: honey
    from: D
    tolerance: 0.1 g
  - wait 30 s
