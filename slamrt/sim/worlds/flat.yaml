# The flat of the paper's Fig. 9 (case study): rooms 1, 2, 3 north of a corridor with doors
# A (room 1's frontier door to a hall), B (room 1 to the corridor), C (corridor to room 2),
# D (room 2 to room 3) and a dark stretch in the corridor's south half.
#
# Perceptual aliasing, by construction: every wall feature of the corridor (pillars, the niche,
# the doors, and the identical tall wardrobe just behind doors B and C) repeats with a period of
# 20 m, and door C is 20 m east of door B. From corridor poses near C (x in [27.5, 34]) every beam
# within the 8 m laser range sees the same walls as at the pose 20 m west, near B, except the few
# beams that pass beside the wardrobe through the door opening into the room (at most 4 of 360
# on the outbound path, y <= 1.2; at most 7 at y = 1.8). The corridor's end walls (x = -1 and
# 46) are beyond the range of those poses. Rooms 1 and 2 differ everywhere else (size,
# furniture), so seeing into room 2 disagrees with room 1.
name: flat
wall_height: 2.5
walls:
  # corridor: y in [0, 2.4], x in [-1, 46]; the south wall has a niche at x = 13 .. 14.2 (+20)
  - polyline: [[-1, 0], [13, 0], [13, -0.4], [14.2, -0.4], [14.2, 0], [33, 0], [33, -0.4],
               [34.2, -0.4], [34.2, 0], [46, 0], [46, 2.4]]
    note: south wall and east end
  - polyline: [[-1, 0], [-1, 2.4], [11.55, 2.4]]
    note: west end, north wall up to door B
  - polyline: [[12.45, 2.4], [31.55, 2.4]]
    note: north wall between doors B and C
  - polyline: [[32.45, 2.4], [46, 2.4]]
    note: north wall east of door C
  # corridor features, repeated every 20 m (3 copies where the corridor is long enough)
  - {box: [2.3, 0, 2.7, 0.25], repeat: 3, step: [20, 0]}
  - {box: [5.8, 0, 6.2, 0.3], repeat: 2, step: [20, 0]}
  - {box: [8.6, 0, 9.6, 0.2], repeat: 2, step: [20, 0]}
  - {box: [15.2, 0, 15.5, 0.3], repeat: 2, step: [20, 0]}
  - {box: [17.8, 0, 18.2, 0.25], repeat: 2, step: [20, 0]}
  - {box: [1.3, 2.15, 1.7, 2.4], repeat: 3, step: [20, 0]}
  - {box: [4.8, 2.1, 5.4, 2.4], repeat: 3, step: [20, 0]}
  - {box: [8.0, 2.15, 8.3, 2.4], repeat: 2, step: [20, 0]}
  - {box: [16.4, 2.1, 16.8, 2.4], repeat: 2, step: [20, 0]}
  # the tall entry wardrobe 0.8 m behind doors B and C (identical, part of the aliased stretch)
  - {box: [10.2, 3.2, 13.8, 3.6], height: 2.2, repeat: 2, step: [20, 0]}
  # room 1: x in [4, 16], y in [2.4, 10], split by a partition at x = 9 with an opening at
  # y = 8.3 .. 9.5: the west part (with door A in its north wall) is new ground when the robot
  # first goes there, so exploring it adds to the map.
  - polyline: [[6, 10], [4, 10], [4, 2.4]]
  - polyline: [[7, 10], [16, 10], [16, 2.4]]
  - polyline: [[4, 10], [4, 12.5], [9, 12.5], [9, 10], [7, 10]]
    note: the hall behind door A (the frontier, never entered)
  - {polyline: [[9, 2.4], [9, 8.3]], note: partition}
  - {polyline: [[9, 9.5], [9, 10]], note: partition}
  - {box: [4.0, 4.5, 4.9, 7.0], height: 0.8, note: sofa}
  - {box: [6.0, 5.5, 7.5, 6.7], height: 0.75, note: table}
  - {box: [13.5, 9.4, 15.6, 10.0], height: 1.8, note: shelf}
  - {box: [14.6, 5.0, 15.6, 6.0], height: 0.9, note: armchair}
  - {box: [10.8, 6.2, 12.0, 7.4], height: 0.5, note: coffee table}
  - {box: [4.0, 9.0, 4.6, 10.0], note: column}
  # room 2: x in [26, 38], y in [2.4, 9.5]; door D to room 3 at y = 5.2 .. 6.1
  - polyline: [[26, 2.4], [26, 9.5], [38, 9.5], [38, 6.1]]
  - polyline: [[38, 5.2], [38, 2.4]]
  - {polyline: [[35.2, 2.4], [35.2, 4.2]], note: partition}
  - {box: [34.5, 6.5, 37.0, 9.5], height: 0.6, note: bed}
  - {box: [26.0, 6.0, 27.2, 8.0], height: 0.75, note: desk}
  - {box: [28.5, 9.0, 31.0, 9.5], height: 2.0, note: wardrobe}
  - {box: [29.5, 5.5, 29.9, 5.9], note: pillar}
  # room 3: x in [38, 46], y in [2.4, 9.5]
  - polyline: [[38, 9.5], [46, 9.5], [46, 2.4]]
  - {box: [44.0, 2.4, 46.0, 4.0], height: 0.9, note: corner cabinet}
  - {box: [40.0, 8.0, 41.5, 9.5], height: 1.2, note: shelf}
  - {box: [43.0, 7.0, 43.5, 7.5], note: pillar}
  - {polyline: [[39.0, 4.0], [40.5, 3.0]], note: slanted screen}
places:
  room1_start: {at: [13.5, 7.5], heading: 180}
  door_a: [6.5, 9.6]
  door_b_inside: [12.0, 2.8]
  door_b: [12.0, 1.2]
  door_c: [32.0, 0.7]
  door_c_inside: [32.0, 2.8]
  room3_drop: {at: [42.0, 6.0], heading: 90}
  door_d_room3: [39.2, 5.65]
  room2_corner: {at: [26.5, 2.9], heading: 45}
regions:
  corridor: {kind: area, rect: [-1, 0, 46, 2.4]}
  dark_stretch: {kind: dark, rect: [19, 0, 25, 1.2]}
  room1: {kind: room, rect: [4, 2.4, 16, 10]}
  room2: {kind: room, rect: [26, 2.4, 38, 9.5]}
  room3: {kind: room, rect: [38, 2.4, 46, 9.5]}
  hall: {kind: area, rect: [4, 10, 9, 12.5]}
  door_a: {kind: door, rect: [6, 9.8, 7, 10.2]}
  door_b: {kind: door, rect: [11.55, 2.2, 12.45, 2.6]}
  door_c: {kind: door, rect: [31.55, 2.2, 32.45, 2.6]}
  door_d: {kind: door, rect: [37.8, 5.2, 38.2, 6.1]}
