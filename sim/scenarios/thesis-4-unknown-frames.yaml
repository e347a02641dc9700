# Thesis simulation 4 where no robot knows where the others started (issue 11): each robot's
# frame is its own start pose; peers' frames come from camera sightings and map matching.
extends: thesis-4
name: thesis-4-unknown-frames
description: "thesis-4, each robot in its own frame"
protocol:
  frames: unknown
