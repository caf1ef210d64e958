# The case study (Colosi et al. 2019, section VI-A) as a dry run of
# statecharts/baselines/slampp.scxml (SLAM++ / Fusion++) with the fake components. Table II has
# no column for these systems (no open-source code); the paper says they behave like ProSLAM
# and, unlike ProSLAM, localize themselves "while it moves in a known location". The column
# expected here is ProSLAM's with Localized at the steps in known places (2, 6, 9, 12).
# Steps 0-13; step 14 (power on again) is a new run: poweron.yaml.
#
# The flags are exactly those of tests/scripts/table2.yaml: like slam.scxml this chart keeps
# mapping (in a new map) once it tracks again and runs the relocalizer against the earlier
# maps, so its relocalizer sees what slam.scxml's sees. It never calls map_repair, so
# `repaired` and the consistency flag are never read.
#
# `expect` is this chart's configuration after the step; `note` gives the expected cell.
- note: "0 user turns robot on - Init"
  flags: {initialized: true}
  expect: [Running, Init]
- note: "1 robot explores room 1 - Mapping"
  flags: {able_to_track: true}
  expect: [Running, Mapping]
- note: "2 robot drives to corridor (known area) - Localized"
  flags: {able_to_localize: true}
  expect: [Running, Localized]
- note: "3 robot explores corridor - Mapping"
  flags: {able_to_localize: false}
  expect: [Running, Mapping]
- note: "4 robot enters dark area, tracking fails - Relocalization"
  flags: {able_to_track: false}
  expect: [Running, Relocalization]
- note: "5 robot exits dark area - Mapping (a new, disconnected map)"
  flags: {able_to_track: true}
  expect: [Running, Mapping]
- note: "6 keeps moving by door C, wrong relocalization by aliasing - Localized (maps joined)"
  flags: {able_to_relocalize: true}
  expect: [Running, Localized]
- note: "7 robot enters room 2 - Mapping (the corrupted map is not noticed)"
  flags: {able_to_relocalize: false, consistent_map: false}
  expect: [Running, Mapping]
- note: "8 robot explores room 2 - Mapping"
  flags: {repaired: true, consistent_map: true}
  expect: [Running, Mapping]
- note: "9 robot re-enters room 1 - Localized (a valid pool)"
  flags: {able_to_localize: true}
  expect: [Running, Localized]
- note: "10 user kidnaps robot to room 3 - Relocalization"
  flags: {able_to_track: false, able_to_localize: false}
  expect: [Running, Relocalization]
- note: "11 robot explores room 3 - Mapping (a new, disconnected map)"
  flags: {able_to_track: true}
  expect: [Running, Mapping]
- note: "12 robot re-enters room 2 - Localized (room 3's map joined to room 2's)"
  flags: {able_to_relocalize: true}
  expect: [Running, Localized]
- note: "13 user turns robot off - N/A (stopped, nothing saved)"
  events: [interrupt]
  expect: [Stopped]
