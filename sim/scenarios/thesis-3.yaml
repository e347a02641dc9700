# Thesis simulation 3: the hexagon turned 180 deg, 5 rectangular obstacles, robots' x shifted by -0.5 m (ch. 4.1)
# A regular hexagon turned 180 deg about its centre is the same hexagon, so the walls are those
# of simulation 1. The thesis does not give the obstacles' sizes or places; ours are below.
extends: thesis-1          # every setting not given here is thesis-1's
name: thesis-3
description: "hexagon r=2.5 m with 5 obstacles, 2000 steps, threshold 8"
arena:                      # thesis-1's rooms, plus
  obstacles:                # our layout: a centre block and four bars
    - {kind: rectangle, centre: [0.0, 0.0], size: [0.5, 0.5]}
    - {kind: rectangle, centre: [1.1, 1.0], size: [0.5, 0.3]}
    - {kind: rectangle, centre: [-1.1, 1.0], size: [0.5, 0.3]}
    - {kind: rectangle, centre: [1.1, -1.0], size: [0.5, 0.3]}
    - {kind: rectangle, centre: [-1.1, -1.0], size: [0.5, 0.3]}
# The robots of simulation 1 with x decreased by 0.5 m to leave room for the centre obstacle (ch. 4.1).
# All robots face +x: the same initial heading (ch. 4.1)
robots:
  - {name: rvr0, pose: [-0.50, -1.80, 0.0]}
  - {name: rvr1, pose: [-0.50, -0.90, 0.0]}
  - {name: rvr2, pose: [-0.50, 0.00, 0.0]}
  - {name: rvr3, pose: [-0.50, 0.90, 0.0]}
  - {name: rvr4, pose: [-0.50, 1.80, 0.0]}
