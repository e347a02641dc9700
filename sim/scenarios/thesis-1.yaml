# Thesis simulation 1: hexagon, 5 robots 0.9 m apart, RMSD threshold 8 (ch. 4.1)
name: thesis-1
description: "hexagon r=2.5 m, 2000 steps, threshold 8"
arena:
  rooms:
    - kind: regular_polygon  # radius about 2.5 m (ch. 4.1); vertex 0 on +x, flat sides facing +-y
      centre: [0.0, 0.0]
      radius: 2.5
      sides: 6
      rotation: 0.0
# Robots on the y axis, 0.9 m apart, centred on the arena (ch. 4.1 gives only the spacing).
# All robots face +x: the same initial heading (ch. 4.1)
robots:
  - {name: rvr0, pose: [0.00, -1.80, 0.0]}
  - {name: rvr1, pose: [0.00, -0.90, 0.0]}
  - {name: rvr2, pose: [0.00, 0.00, 0.0]}
  - {name: rvr3, pose: [0.00, 0.90, 0.0]}
  - {name: rvr4, pose: [0.00, 1.80, 0.0]}
steps: 2000               # ch. 4.1

dt: 0.1                    # one simulator step = 0.1 s

# --- settings the thesis does not give (our choices unless a chapter is cited) ---
robot:                     # Sphero RVR
  footprint: square        # body about 0.2 x 0.2 m, what the other robots' lidars see
  size: 0.2
  collision_radius: 0.1    # inscribed disc: turning in place is never blocked
  wheel_base: 0.18         # track-to-track distance
  odometry:
    wheel_sigma: 0.01      # 1 % encoder noise per wheel and step (the ARGoS runs were near-perfect)
    slip_mean: 0.0         # no wheel slip; e.g. 0.05 / 0.03 for the ground-truth comparison
    slip_sigma: 0.0
lidar:                     # YDLidar X4 at 10 Hz (ch. 3.2.3)
  beams: 505
  rate: 10.0
  angle_min: -3.141592653589793   # -pi, REP-103 counter-clockwise
  fov: 6.283185307179586          # 360 deg
  range_min: 0.12
  range_max: 10.0
  range_sigma: 0.01        # Gaussian range noise (m)
  zero_fraction: 0.2       # about 20 % zero readings, clustered (ch. 3.2.3)
  zero_sector_centre: -1.5707963267948966  # robot's right: the lidar is turned 90 deg right (ch. 3.2.3)
  zero_sector_fill: 0.9    # share of zeros inside that sector
proximity:
  count: 8                 # sensors in a ring, sensor 0 forward
  max_range: 0.4           # limited to 0.4 m (ch. 3.1.1)
camera:                    # omnidirectional colour-blob camera (ch. 3.1.1)
  range: 1.0               # = the protocol's 1 m message distance
  fov: 6.283185307179586
behaviour:                 # ballistic random walk with obstacle avoidance (ch. 2.1, 3.1.2)
  forward_speed: 0.15      # m/s
  turn_rate: 1.5707963267948966   # pi/2 rad/s, in place
  obstacle_threshold: 0.1  # m from the body edge, forward sensors
  avoidance_half_angle: 0.7853981633974483  # sensors within 45 deg of the heading count as forward
  turn_min: 0.7853981633974483    # random turn uniform in [45, 180] deg, random side
  turn_max: 3.141592653589793
slam:                      # ICP input thinned and loop closures sampled for speed in these small arenas (docs/speed.md)
  frontend:
    max_range: 8.0           # ICP uses returns up to 8 m (the lidar reaches 10 m): the 5.9 m passage of thesis-4/5
                             # needs its far ends, or scan matching slides along it (4 m: ATE 0.03 m in thesis-4)
    register_every_scan: false  # a scan is matched only when the wheels say it is a keyframe (Gmapping's linearUpdate /
                             # angularUpdate): most SLAM scans lie between keyframes (docs/speed.md)
    keyframe_distance: 0.5   # a keyframe every 0.5 m (default 0.25) and every second scan of a turn in place
    keyframe_rotation: 1.0   # (2 Hz SLAM at pi/2 rad/s: 0.79 rad a scan; default 0.25): half the keyframes, the same
                             # SLAM ATE; the local map keeps its density through swarm.map_scan_spacing (docs/speed.md)
    registration:
      scan_voxel_size: 0.1   # query scan down-sampled to 10 cm (default 5 cm)
      max_points_per_voxel: 3  # local-map points per 10 cm voxel (default 10)
      convergence: 0.001     # ICP stops once a step moves the pose < 1 mm (default 0.1 mm), a tenth of the
                             # lidar's 1 cm noise: 45 % less ICP time (docs/speed.md)
  loop_closure:
    max_candidates: 1        # one past place verified per check (default 2): in these arenas every place is
                             # revisited every few metres, so a check nearly always closes (docs/speed.md)
    final_pass: false        # no second look for loops at the end (default on): the maps the protocol exchanges
                             # are made while the run goes, and every place here is closed within metres anyway
  odometry_calibration:
    enabled: false           # no heading-drift estimate nor heading-noise scale (default on): the simulated wheels
                             # have noise but no systematic drift (robot.odometry), and the tables stay as measured
grid:
  resolution: 0.05         # Gmapping's default cell size
  max_usable_range: 0.4    # Gmapping maxUrange = 0.4 m (ch. 2.2.1)
protocol:
  threshold: 8.0   # RMSD acceptance threshold (ch. 4.1)
  max_distance: 1.0        # messages from farther than 1 m are ignored (ch. 2.3)
  map_update_interval: 2.0 # map_saver re-spawn delay of 2 s (ch. 2.2.2)
swarm:                     # each robot's pipeline (node.config.SwarmSection)
  publish_interval: 20.0   # least time between two map messages of a robot (s); gives received counts of
                           # the order of the thesis' Table 4.1 (docs/thesis-comparison.md)
  slam_every: 5            # SLAM takes every 5th sweep: 10 Hz lidar -> 2 Hz SLAM and pose topic
  map_scan_spacing: [0.25, 0.25]  # the local map draws a SLAM scan every 0.25 m or 0.25 rad, keyframe or not, as
                           # it drew the keyframes before they were sparser: the thesis' 0.4 m usable range leaves
                           # gaps between scans farther apart, and the lidar's dead sector turns with the robot,
                           # so a turn's scans fill in what the others miss
