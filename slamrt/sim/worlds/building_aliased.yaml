# A stress test beside the Fig. 10 building (building.yaml): the same building, except that
# the east south room E1 holds the furniture of the west south room W1, moved 20 m east, so
# that a robot put down in E1 sees the room the map holds at W1. The hallway's doors by the
# two rooms sit at the same offsets (south 4-5 and 24-25, north 6-7 and 26-27), so the
# hallway does not tell the wings apart either, except by its pillars and its end walls
# (x = 0 and x = 30), which the robot sees only once it is out in the hallway. Scenario
# kidnap_aliased.yaml drops the robot in E1 (the paper's position (2)): a relocalizer is
# expected to merge it onto W1, and only a chart that checks and repairs its map can undo it.
name: building_aliased
wall_height: 2.5
walls:
  - rect: [0, 0, 30, 20]
  # hallway south wall (y = 9) with doors to the south rooms at x = 4..5, 14..15, 24..25
  - polyline: [[0, 9], [4, 9]]
  - polyline: [[5, 9], [14, 9]]
  - polyline: [[15, 9], [24, 9]]
  - polyline: [[25, 9], [30, 9]]
  # hallway north wall (y = 11) with doors at x = 6..7, 15.5..16.5, 26..27
  - polyline: [[0, 11], [6, 11]]
  - polyline: [[7, 11], [15.5, 11]]
  - polyline: [[16.5, 11], [26, 11]]
  - polyline: [[27, 11], [30, 11]]
  # walls between the rooms
  - polyline: [[10, 0], [10, 9]]
  - polyline: [[20, 0], [20, 9]]
  - polyline: [[10, 11], [10, 20]]
  - polyline: [[20, 11], [20, 20]]
  # hallway pillars, irregular
  - {box: [2.0, 8.7, 2.3, 9.0]}
  - {box: [8.5, 11.0, 9.0, 11.3]}
  - {box: [11.5, 8.75, 11.8, 9.0]}
  - {box: [18.0, 11.0, 18.4, 11.25]}
  - {box: [21.3, 8.7, 21.8, 9.0]}
  - {box: [28.5, 11.0, 28.8, 11.3]}
  - {box: [6.3, 8.75, 6.9, 9.0]}
  - {box: [13.0, 11.0, 13.3, 11.35]}
  - {box: [17.0, 8.7, 17.25, 9.0]}
  - {box: [19.4, 11.0, 20.2, 11.2]}
  - {box: [22.8, 11.0, 23.1, 11.3]}
  - {box: [27.6, 8.75, 28.4, 9.0]}
  - {box: [3.0, 11.0, 3.6, 11.25]}
  - {box: [9.4, 8.7, 9.7, 9.0]}
  # west south room (W1)
  - {box: [1, 1, 3, 2]}
  - {box: [7, 2, 8, 5]}
  - {box: [1.0, 6.5, 2.0, 8.0]}
  - {polyline: [[5, 0], [5, 2.5]]}
  # west north room (W2)
  - {box: [2, 17, 5, 18]}
  - {box: [7.5, 13, 8.5, 14]}
  - {box: [1, 12, 1.6, 15]}
  # middle south room (M1)
  - {box: [12, 2, 13, 3]}
  - {box: [16, 5, 18, 6]}
  - {polyline: [[18, 0], [18, 2], [19, 2]]}
  # middle north room (M2)
  - {box: [11, 18, 14, 19.5]}
  - {box: [17, 13, 18.5, 14.5]}
  - {box: [12.5, 14, 13, 16]}
  # east south room (E1): furnished as W1, 20 m east
  - {box: [21, 1, 23, 2]}
  - {box: [27, 2, 28, 5]}
  - {box: [21.0, 6.5, 22.0, 8.0]}
  - {polyline: [[25, 0], [25, 2.5]]}
  # east north room (E2)
  - {box: [21, 16, 24, 17]}
  - {box: [27, 12, 28, 15]}
  - {box: [25, 19, 26, 20]}
places:
  p0: {at: [5.5, 5.0], heading: 90}
  p1: [15.0, 15.5]
  p2: {at: [25.0, 5.0], heading: 180}
  w1_door: [4.5, 8.6]
  m2_door: [16.0, 12.0]
  e1_door: [24.5, 8.6]
regions:
  hallway: {kind: area, rect: [0, 9, 30, 11]}
  w1: {kind: room, rect: [0, 0, 10, 9]}
  w2: {kind: room, rect: [0, 11, 10, 20]}
  m1: {kind: room, rect: [10, 0, 20, 9]}
  m2: {kind: room, rect: [10, 11, 20, 20]}
  e1: {kind: room, rect: [20, 0, 30, 9]}
  e2: {kind: room, rect: [20, 11, 30, 20]}
