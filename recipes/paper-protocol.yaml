# yaml-language-server: $schema=../schemas/recipe.schema.json
recipe: QuaMa in-distribution protocol
description: >-
  The paper's in-distribution set on container-A-like conditions: water, honey and coix at
  targets of 10, 20 and 30 g, taring between pours. Success is within 1 g (Succ@1g).
steps:
  - pour 10 g water from A
  - tare
  - pour 20 g water from A
  - tare
  - pour 30 g water from A
  - tare
  - pour 10 g honey from D
  - wait 10 s
  - tare
  - pour 20 g honey from D
  - wait 10 s
  - tare
  - pour 30 g honey from D
  - wait 10 s
  - tare
  - pour 10 g coix from E
  - tare
  - pour 20 g coix from E
  - tare
  - pour 30 g coix from E
