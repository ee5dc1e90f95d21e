# yaml-language-server: $schema=../schemas/recipe.schema.json
recipe: soy vinaigrette
description: >-
  A kitchen dressing, scaled by servings: oil, dark soy sauce, honey and water poured into the
  beaker on the 0.01 g balance.
parameters:
  servings: {default: 1, min: 1, max: 4, description: "portions of about 75 g"}
steps:
  - pour 30 * servings g oil from C
  - pour 10 * servings g dark soy sauce from F within 0.5 g
  - pour: 1 * servings tbsp
    material: honey
    from: D
    tolerance: 1 g
  - wait 3 s                     # let the honey drain off the lip
  - pour 15 * servings ml water from A into V
