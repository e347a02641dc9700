# Thesis simulation 6: the obstacle hexagon with doubled radius, 10 robots 0.45 m apart along y from y = -0.55 m (ch. 4.1)
# The whole simulation-3 arena (walls and obstacles) scaled by 2.
extends: thesis-3          # every setting not given here is thesis-3's (so thesis-1's)
name: thesis-6
description: "hexagon r=5 m with 5 obstacles, 10 robots, 5000 steps, threshold 8"
arena:
  rooms:
    - kind: regular_polygon  # radius doubled to 5 m (ch. 4.1); vertex 0 on +x, flat sides facing +-y
      centre: [0.0, 0.0]
      radius: 5.0
      sides: 6
      rotation: 0.0
  obstacles:                # our layout: a centre block and four bars
    - {kind: rectangle, centre: [0.0, 0.0], size: [1.0, 1.0]}
    - {kind: rectangle, centre: [2.2, 2.0], size: [1.0, 0.6]}
    - {kind: rectangle, centre: [-2.2, 2.0], size: [1.0, 0.6]}
    - {kind: rectangle, centre: [2.2, -2.0], size: [1.0, 0.6]}
    - {kind: rectangle, centre: [-2.2, -2.0], size: [1.0, 0.6]}
# 10 robots along y from y = -0.55 m, 0.45 m apart (ch. 4.1). The thesis gives no x: we use
# x = -1.0 m, simulation 3's -0.5 m doubled with the arena, clear of the centre obstacle.
# All robots face +x: the same initial heading (ch. 4.1)
robots:
  - {name: rvr0, pose: [-1.00, -0.55, 0.0]}
  - {name: rvr1, pose: [-1.00, -0.10, 0.0]}
  - {name: rvr2, pose: [-1.00, 0.35, 0.0]}
  - {name: rvr3, pose: [-1.00, 0.80, 0.0]}
  - {name: rvr4, pose: [-1.00, 1.25, 0.0]}
  - {name: rvr5, pose: [-1.00, 1.70, 0.0]}
  - {name: rvr6, pose: [-1.00, 2.15, 0.0]}
  - {name: rvr7, pose: [-1.00, 2.60, 0.0]}
  - {name: rvr8, pose: [-1.00, 3.05, 0.0]}
  - {name: rvr9, pose: [-1.00, 3.50, 0.0]}
steps: 5000               # ch. 4.1
