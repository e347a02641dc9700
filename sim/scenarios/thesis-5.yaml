# Thesis simulation 5: the two-room arena, robots 0.6 m apart inside the first room (ch. 4.1)
extends: thesis-4          # every setting not given here is thesis-4's
name: thesis-5
description: "two rooms, 5000 steps, threshold 8, start in the first room"
# The line of simulation 4 translated 5 m along y, spacing 0.6 m, inside the first room (ch. 4.1).
# All robots face +x: the same initial heading (ch. 4.1)
robots:
  - {name: rvr0, pose: [0.00, 3.80, 0.0]}
  - {name: rvr1, pose: [0.00, 4.40, 0.0]}
  - {name: rvr2, pose: [0.00, 5.00, 0.0]}
  - {name: rvr3, pose: [0.00, 5.60, 0.0]}
  - {name: rvr4, pose: [0.00, 6.20, 0.0]}
