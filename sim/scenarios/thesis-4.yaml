# Thesis simulation 4: two hexagonal rooms joined by a passage, robots along the junction (ch. 4.1)
# The thesis gives no drawing we can read: each room is the thesis-1 hexagon; the rooms lie
# 10 m apart along y, flat sides facing, joined by a 1 m wide passage through the origin.
extends: thesis-1          # every setting not given here is thesis-1's
name: thesis-4
description: "two rooms, 5000 steps, threshold 8"
arena:
  rooms:
    - kind: regular_polygon  # first room: a thesis-1 hexagon centred 5 m up the y axis
      centre: [0.0, 5.0]
      radius: 2.5
      sides: 6
      rotation: 0.0
    - kind: regular_polygon  # second room, 5 m down the y axis
      centre: [0.0, -5.0]
      radius: 2.5
      sides: 6
      rotation: 0.0
    - kind: rectangle        # the passage: 1 m wide along the y axis, overlapping both rooms by 0.1 m
      centre: [0.0, 0.0]
      size: [1.0, 5.870]
# The initial poses of simulations 1-2 (thesis-1's), which lie along the passage (ch. 4.1, 4.3.3).
steps: 5000               # ch. 4.1
