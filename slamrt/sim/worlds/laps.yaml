# A closed loop driven ten times (issue 4, Localized mode): a ring corridor, 2.5 m wide,
# around a central block, in a 12 x 9 m hall. The walls carry pillars and niches placed
# irregularly, so that every stretch of the ring looks different to the laser (no long
# featureless wall, no two corners alike). The robot starts on the south side heading east
# and drives the ring counter-clockwise; each lap is one labelled step, so lap boundaries are
# the steps' frame spans. The loop is about 27 m long (1 min per lap at 0.45 m/s).
name: laps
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
  - {label: "Lap 3", path: *lap}
  - {label: "Lap 4", path: *lap}
  - {label: "Lap 5", path: *lap}
  - {label: "Lap 6", path: *lap}
  - {label: "Lap 7", path: *lap}
  - {label: "Lap 8", path: *lap}
  - {label: "Lap 9", path: *lap}
  - label: "Lap 10"
    path: *lap
    stop: true
