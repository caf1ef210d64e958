# The case study of the paper (section VI-A, Fig. 9, Table II), steps 0 to 14 as in
# DESIGN.md section 7. Only the world and the robot are scripted: no step sets a flag.
name: case_study
world: flat
seed: 0
rate: 10
robot: {speed: 0.3, turn_rate: 60, radius: 0.17}
laser2d: {beams: 360, fov: 360, max_range: 8, range_noise: 0.01, dropout: 0.01, dark: empty}
lidar3d: {rings: 16, vertical_fov: 30, azimuth_step: 1, max_range: 20, height: 0.4}
odometry: {trans: 0.02, rot: 0.02}
start: room1_start
steps:
  - label: "User turns robot on"                       # 0
    wait: 2.0
  - label: "Robot explores Room 1"                     # 1: east part, then the west part
    path: [[12.5, 8.9], [8.0, 8.9], [5.5, 8.0], [5.5, 3.5], [8.0, 3.5], [8.2, 7.5], door_a]
  - label: "Robot drives to corridor"                  # 2: back through room 1 to door B
    path: [[8.0, 8.9], [10.0, 8.9], [10.0, 5.0], [14.2, 4.4], [14.2, 2.8], door_b_inside]
  - label: "Robot explores corridor"                   # 3
    path: [door_b, [13.0, 0.7], [18.99, 0.7]]   # straight on; ends just before the dark
  - label: "Robot enters dark area"                    # 4: every frame in the dark stretch
    path: [[24.98, 0.7]]
  - label: "Robot exits dark area"                     # 5
    path: [[27.0, 0.7]]
  - label: "Robot keeps on moving"                     # 6: the stretch that looks like B's,
    path: [[34.0, 0.7], [33.0, 0.7]]                   #    a little past door C and back
  - label: "Robot enters Room 2"                       # 7: back to door C, through it and
    path: [door_c, door_c_inside, [33.9, 2.8]]         #    past the entry wardrobe: in the room
  - label: "Robot explores Room 2"                     # 8: one sweep, no loop inside the room
    path: [[34.2, 2.8], [34.2, 5.0], [31.0, 5.0], [28.0, 5.0], [28.0, 8.0]]
  - label: "Robot reenters Room 1"                     # 9: corridor's north half, not dark,
    path: [[28.0, 3.0], [29.8, 2.8], door_c_inside, [32.0, 1.8], [12.0, 1.8], door_b_inside,
           [14.2, 2.8], [14.2, 5.0], [13.0, 7.5], [12.5, 8.9], [10.0, 8.9]]  # then the room
  - label: "User kidnaps robot to Room 3"              # 10: the first scan after the teleport
    kidnap: room3_drop
    wait: 0.1
  - label: "Robot explores Room 3"                     # 11
    path: [[44.5, 5.5], [44.5, 8.5], [42.5, 8.5], [40.0, 6.5], door_d_room3]
  - label: "Robot re-enters Room 2"                    # 12
    path: [[36.8, 5.65], [33.0, 5.5], [30.5, 5.2], [30.5, 6.5]]
  - label: "User turns robot off"                      # 13: no scan; the run's end (interrupt)
    power_off: true
  - label: "User turns robot on"                       # 14: a corner of room 2, next session
    power_on: room2_corner
    wait: 2.0
    path: [[28.5, 4.5], [29.0, 7.0]]
    stop: true
