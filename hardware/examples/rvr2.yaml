# Robot 2 of the thesis' four-robot swarm (ch. 3.2, ch. 5): `graphslam robot --config rvr2.yaml` on its Pi.
# The four files differ only in the id, the start pose and the Zenoh peers; see robot.yaml for every key.
# Start poses: the robots stand 0.5 m apart on a line, all facing +x (known initial poses, one world frame).
# Network: Pi i has address 192.168.1.10i, listens on port 7447 and connects to the three others, so the
# swarm also forms where multicast is blocked (many Wi-Fi access points drop it).

robot:
  id: 2
  initial_pose: [0.0, 1.0, 0.0]

lidar:
  port: /dev/ttyUSB0
rvr:
  port: /dev/ttyS0

camera:
  mode: oakd
  oakd:
    detector:
      min_red_pixels: 300        # the detection threshold; tune it to the arena's light

grid:
  max_usable_range: 0.4          # the thesis' Gmapping maxUrange (not a default: the grid's is 30 m)

protocol:
  swarm_id: thesis
  swarm_ids: [0, 1, 2, 3]
  threshold: 8.0                 # the thesis ran 8 and 4

zenoh:
  listen: [tcp/0.0.0.0:7447]
  endpoints: [tcp/192.168.1.100:7447, tcp/192.168.1.101:7447, tcp/192.168.1.103:7447]
  multicast_scouting: false

output:
  directory: out/rvr2
