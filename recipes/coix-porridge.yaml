# yaml-language-server: $schema=../schemas/recipe.schema.json
recipe: coix porridge (dry mix)
description: Job's tears and water for one bowl of porridge, before cooking.
parameters:
  bowls: {default: 1, min: 1, max: 2}
steps:
  - pour 60 * bowls g coix from E within 2 g
  - tare
  - pour 100 * bowls g water from A
