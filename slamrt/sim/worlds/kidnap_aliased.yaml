# The kidnapping experiment of kidnap.yaml in building_aliased.yaml: the second kidnapping puts
# the robot in E1, a room furnished as W1, where the run began (a stress test: see the world's
# header; not part of the default sweep).
name: kidnap_aliased
world: building_aliased
seed: 0
rate: 10
robot: {speed: 0.5, turn_rate: 60, radius: 0.25}
laser2d: {beams: 360, fov: 360, max_range: 10, range_noise: 0.01, dropout: 0.01}
lidar3d: {rings: 16, vertical_fov: 30, azimuth_step: 1, max_range: 20, height: 0.5}
odometry: {trans: 0.02, rot: 0.02}
start: p0
steps:
  - label: "Robot starts at (0)"
    wait: 2.0
  - label: "Robot explores from (0) to (1)"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0], [6.0, 7.0], [4.5, 7.5], w1_door, [4.5, 10.0],
           [16.0, 10.0], m2_door, p1]
  - label: "Robot is kidnapped back to (0), inside the mapped area"
    kidnap: p0
    wait: 1.0
  - label: "Robot drives to (1) again, through the mapped area"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0], [6.0, 7.0], [4.5, 7.5], w1_door, [4.5, 10.0],
           [16.0, 10.0], m2_door, p1]
  - label: "Robot is kidnapped to (2), outside the mapped area"
    kidnap: p2
    wait: 1.0
  - label: "Robot explores the east wing"
    path: [[24.5, 7.5], e1_door, [24.5, 10.0], [26.5, 10.0], [26.5, 12.5], [24.5, 14.5],
           [26.5, 12.5], [26.5, 10.0]]
  - label: "Robot drives back into the mapped area"
    path: [[12.0, 10.0], [4.5, 10.0], w1_door, [4.5, 7.5]]
    stop: true
