# yaml-language-server: $schema=../schemas/recipe.schema.json
recipe: soy glaze
description: A sweet soy glaze for grilling, in kitchen measures.
steps:
  - pour 2 tbsp dark soy sauce from F
  - pour 1 tbsp honey from D
  - wait 3 s
  - pour 2 tbsp water from A
  - pour 1 tsp vegetable oil from C within 0.5 g
