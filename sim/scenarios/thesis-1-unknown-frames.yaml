# Thesis simulation 1 where no robot knows where the others started (issue 11): each robot's
# frame is its own start pose; peers' frames come from camera sightings and map matching.
extends: thesis-1
name: thesis-1-unknown-frames
description: "thesis-1, each robot in its own frame"
protocol:
  frames: unknown
