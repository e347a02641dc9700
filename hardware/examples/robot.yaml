# One robot of the swarm: `graphslam robot --config robot.yaml`.
# Any subset of keys overlays the defaults; every key below is shown with its default
# unless the comment says otherwise. Units: metres, radians, seconds.

robot:
  id: 0                          # unique in the swarm; must be listed in protocol.swarm_ids
  initial_pose: [0.0, 0.0, 0.0]  # known start pose x, y, theta in the world frame all robots share;
                                 # with protocol.frames: unknown it must stay 0, 0, 0 (the frame is the start)

lidar:                           # YDLidar X4 on its USB serial bridge
  port: /dev/ttyUSB0             # a udev name (/dev/serial/by-id/...) survives re-plugging in any order
  beams: 720                     # one revolution is resampled into this many equal bins
  range_min: 0.12
  range_max: 10.0
  mount_yaw_deg: 0.0             # where the lidar's 0 deg points in the robot frame, counter-clockwise
                                 # (the thesis' "simple" RVR has it turned 90 deg to the right: -90)

rvr:                             # Sphero RVR on the Raspberry Pi's UART (enable it with raspi-config)
  port: /dev/ttyS0
  stream_period_ms: 50           # odometry (locator + quaternion) every 50 ms
  control_timeout_ms: 500        # the RVR stops by itself when no drive command came for this long
  leds_red: true                 # all LEDs red, so the other robots' cameras detect this one
  wake_delay_s: 2.0

camera:
  mode: oakd                     # oakd | fake (the fake camera at link) | always (stand-in that always sees a
                                 # robot, without position) | never (no camera)
  detect_interval_s: 0.5         # look this often; each sighting publishes the global map
  link: null                     # fake: the fake camera's port, e.g. /tmp/fakes/camera-0 (python -m hardware.fakes swarm)
  identity: sole_peer            # all LEDs are red: a sighting is the only other robot of protocol.swarm_ids, else
                                 # the only peer heard, else unidentified (dropped by the frame estimation); none
  oakd:                          # hardware.oakd.OakdConfig
    camera: {width: 640, height: 400, fps: 10.0, socket: CAM_A, depth: true, sync_threshold_s: 0.05}
                                 # depth: stereo depth aligned to the colour camera, for the sighting's range
    detector:
      window: {left: 0.0, top: 0.3, right: 1.0, bottom: 0.7}  # observation window, fractions of the frame
      min_red_pixels: 300        # the threshold: red pixels in the window that mean "a robot is in view"
      spatial:                   # the red blob's range and bearing (hardware.blob_position)
        hfov_deg: 69.0           # colour camera's horizontal field of view; fx: null / cx: null derive from it
        mount_x: 0.05            # camera position (m) and heading (rad) in the robot frame
        mount_y: 0.0
        mount_yaw: 0.0
        target_offset: 0.1       # the seen robot's centre lies this far behind its LEDs
        depth_min_m: 0.2         # valid depths; 0 (no depth), NaN and others are ignored
        depth_max_m: 8.0
        min_depth_pixels: 20     # blob pixels with valid depth needed for a sighting
        full_confidence_pixels: 1500

grid:
  resolution: 0.05
  max_usable_range: 0.4          # not a default (30 m): the thesis' Gmapping maxUrange, returns are cut to
                                 # 0.4 m for the map; set it in every robot's file

protocol:
  swarm_id: swarm                # robots of one swarm share this name (it is in the Zenoh keys)
  swarm_ids: [0, 1, 2, 3]        # not a default (null accepts any id): maps from other ids are ignored
  threshold: 8.0                 # accept a map iff its RMSD to what the robot holds is >= this (grey levels)
  max_distance: 1.0              # ignore maps from robots farther away than this
  map_update_interval: 2.0       # re-rasterise the local map this often
  key: null                      # a shared secret signs and checks every message (HMAC-SHA256); never ""
  # per-robot identity instead of key (docs/security.md): this robot's Ed25519 private key, every robot's public key
  # signing_key_file: /etc/graphslam/rvr0.pem
  # public_keys: {0: "base64...", 1: "base64...", 2: "base64...", 3: "base64..."}
  epoch_file: null               # keeps message freshness across restarts; null: output.directory/epoch
  frames: shared                 # shared: all robots know their start poses in one world frame (initial_pose);
                                 # unknown: each robot's frame is its start, peers' frames come from sightings

swarm:
  pose_source: slam              # slam | odometry (raw wheel odometry, a baseline) | off (no local map, relay only)
  publish_interval: 0.0          # least time between two global-map messages; 0 = every sighting
  slam_every: 1                  # feed every n-th scan to the pose source

zenoh:
  endpoints: []                  # peers to connect to, e.g. [tcp/192.168.1.11:7447]
  listen: null                   # e.g. [tcp/0.0.0.0:7447]; null keeps Zenoh's default
  multicast_scouting: true       # find peers on the local network without endpoints

behaviour:
  mode: random_walk              # random_walk | external ("LEFT RIGHT" lines, see external_source) | none
  walk:
    forward_speed: 0.15
    turn_rate: 1.5707963267948966
    obstacle_threshold: 0.35     # turn when a beam within avoidance_half_angle of ahead reads less
    avoidance_half_angle: 0.7853981633974483
    turn_min: 0.7853981633974483 # random turn in place, either side, between turn_min and turn_max
    turn_max: 3.141592653589793
  track_width: 0.18
  full_scale_speed: 1.0          # m/s of a full normalised tank command; calibrate on your RVR
  external_source: "-"           # external mode: stdin, or a file / FIFO path
  external_timeout_s: 0.5

reconnect:                       # a dead driver is reopened after 0.5, 1, 2, 4, ... s (at most max_s)
  initial_s: 0.5
  factor: 2.0
  max_s: 10.0

output:
  directory: out/robot           # map (own) / global_map .yaml+.<n>.pgm+.png, trajectory.tum, summary.json
  save_interval_s: 10.0          # also written on Ctrl-C and SIGTERM
