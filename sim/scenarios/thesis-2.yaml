# Thesis simulation 2: as simulation 1 with RMSD threshold 4 (ch. 4.1)
extends: thesis-1          # every setting not given here is thesis-1's
name: thesis-2
description: "hexagon r=2.5 m, 2000 steps, threshold 4"
protocol:
  threshold: 4.0           # RMSD acceptance threshold (ch. 4.1)
