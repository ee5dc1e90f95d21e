# yaml-language-server: $schema=../schemas/recipe.schema.json
recipe: honey milk
description: Warm-drink base for one mug; the honey goes in first so the milk rinses it off the vessel wall.
parameters:
  sweetness: {default: 1.5, min: 0, max: 3, description: "tablespoons of honey"}
steps:
  - pour: sweetness tbsp
    material: honey
    from: D
  - wait 5 s
  - pour: 200 g
    material: whole milk
    from: B
    tolerance: 2 g
