"""One robot's pipeline, the same in every world: SLAM → local map → protocol agent.

Composes ``graphslam``, ``occupancy`` and ``exchange``; the simulator, the log
replay and the on-robot runtime drive it, the command line sits above them.
"""
