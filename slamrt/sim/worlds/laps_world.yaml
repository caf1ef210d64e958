# The world of the laps scenario: a 12 x 9 m hall with a 7 x 4 m block in the middle, the
# ring corridor around it 2.5 m wide. Pillars and niches on both walls of the ring, spaced
# irregularly, so that scan matching is well conditioned everywhere and no stretch repeats.
# A side room east of the ring, through a door (y = 2.6 .. 3.6) and a 4 m passage, is new
# ground for a detour.
name: laps_world
wall_height: 2.5
walls:
  - polyline: [[12, 2.6], [12, 0], [0, 0], [0, 9], [12, 9], [12, 3.6]]
    note: the hall, with the door to the side room in its east wall
  - polyline: [[12, 2.6], [16, 2.6], [16, -1], [21, -1], [21, 7], [16, 7], [16, 3.6],
               [12, 3.6]]
    note: the side room (x 16 .. 21), through a 4 m passage from the door (seen from the ring
      only through the passage)
  - {box: [17.5, -1.0, 19.0, -0.4], note: side room cabinet}
  - {box: [20.2, 1.5, 21.0, 3.5], note: side room desk}
  - {box: [18.2, 4.8, 18.7, 5.3], note: side room pillar}
  - {polyline: [[19.5, 7.0], [19.5, 5.8]], note: side room partition}
  - {box: [16.0, 5.5, 16.6, 7.0], note: side room shelf}
  - box: [2.5, 2.5, 9.5, 6.5]
    note: the central block
  # outer wall features (south, east, north, west), irregular sizes and gaps
  - {box: [1.2, 0, 1.5, 0.3]}
  - {box: [3.6, 0, 4.4, 0.25]}
  - {box: [6.9, 0, 7.2, 0.4]}
  - {box: [9.1, 0, 9.5, 0.2]}
  - {box: [11.7, 1.1, 12, 1.6]}
  - {box: [11.6, 3.9, 12, 4.2]}
  - {box: [11.75, 6.0, 12, 7.1]}
  - {box: [10.0, 8.7, 10.6, 9]}
  - {box: [7.6, 8.6, 7.9, 9]}
  - {box: [4.2, 8.75, 5.5, 9]}
  - {box: [1.5, 8.7, 1.8, 9]}
  - {box: [0, 6.8, 0.35, 7.2]}
  - {box: [0, 4.4, 0.2, 5.4]}
  - {box: [0, 2.0, 0.3, 2.3]}
  # inner (block) wall features
  - {box: [3.4, 2.25, 3.8, 2.5]}
  - {box: [5.9, 2.3, 6.5, 2.5]}
  - {box: [8.5, 2.2, 8.8, 2.5]}
  - {box: [9.5, 3.3, 9.8, 3.6]}
  - {box: [9.5, 5.2, 9.7, 6.0]}
  - {box: [7.0, 6.5, 7.5, 6.75]}
  - {box: [4.6, 6.5, 4.9, 6.8]}
  - {box: [2.2, 5.6, 2.5, 6.0]}
  - {box: [2.3, 3.4, 2.5, 4.5]}
places:
  start: {at: [3.0, 1.25], heading: 0}
  sw_a: [5.0, 1.25]
  se: [10.75, 1.25]
  ne: [10.75, 7.75]
  nw: [1.25, 7.75]
  sw: [1.25, 1.25]
  door: [10.75, 3.1]
  passage: [12.5, 3.1]
  room_in: [17.0, 3.1]
regions:
  ring: {kind: area, polygon: [[0, 0], [12, 0], [12, 9], [0, 9]]}
  side_room: {kind: room, rect: [16, -1, 21, 7]}
