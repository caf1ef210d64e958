# The laps scenario with a detour: two laps of the ring, then a lap through the side room east
# of the ring (new ground: Localized must end there and Mapping resume), then a lap of the
# ring again (known ground: Localized again).
name: laps_detour
world: laps_world.yaml
seed: 0
rate: 10
robot: {speed: 0.45, turn_rate: 60, radius: 0.2}
laser2d: {beams: 360, fov: 360, max_range: 8, range_noise: 0.01, dropout: 0.01}
lidar3d: {rings: 16, vertical_fov: 30, azimuth_step: 1, max_range: 20, height: 0.4}
odometry: {trans: 0.02, rot: 0.02}
start: start
steps:
  - label: "Robot turns on"
    wait: 1.0
  - label: "Lap 1"
    path: &lap [sw_a, se, ne, nw, sw, start]
  - {label: "Lap 2", path: *lap}
  - label: "Lap 3, through the side room"
    path: [sw_a, se, door, passage, room_in, [17.2, 0.0], [19.8, 0.0], [19.8, 4.2], [17.2, 4.2],
           room_in, passage, door, ne, nw, sw, start]
  - label: "Lap 4"
    path: *lap
    stop: true
