# Table II (Colosi et al. 2019, section VI-A), ProSLAM column, as a dry run of
# statecharts/baselines/proslam.scxml with the fake components. Steps 0-13; step 14 (power on
# again) is a new run: poweron.yaml.
#
# The flags are exactly those of tests/scripts/table2.yaml: the same world, the same
# components. Like slam.scxml, this chart keeps mapping (in a new map) once it tracks again
# and runs the relocalizer against the earlier maps, so its relocalizer sees what slam.scxml's
# sees: fooled by the aliasing at 6, right at 12. It never calls map_repair, so `repaired`
# (step 8) and the consistency flag are never read; they keep table2.yaml's values. (The fake
# components never change a flag themselves; see orbslam2.yaml.)
#
# `expect` is this chart's configuration after the step; `note` gives Table II's cell.
- note: "0 user turns robot on - Table II: Init"
  flags: {initialized: true}
  expect: [Running, Init]
- note: "1 robot explores room 1 - Table II: Mapping"
  flags: {able_to_track: true}
  expect: [Running, Mapping, Tracking]
- note: "2 robot drives to corridor (known area) - Table II: Mapping (the closure is optimized)"
  flags: {able_to_localize: true}
  expect: [Running, Mapping, LoopClosed]
- note: "3 robot explores corridor - Table II: Mapping"
  flags: {able_to_localize: false}
  expect: [Running, Mapping, Tracking]
- note: "4 robot enters dark area, tracking fails - Table II: Relocalization"
  flags: {able_to_track: false}
  expect: [Running, Relocalization]
- note: "5 robot exits dark area - Table II: Mapping (a new, disconnected map)"
  flags: {able_to_track: true}
  expect: [Running, Mapping, Tracking]
- note: "6 keeps moving by door C, wrong closure by aliasing - Table II: Mapping (maps joined)"
  flags: {able_to_relocalize: true}
  expect: [Running, Mapping, LoopClosed]
- note: "7 robot enters room 2 - Table II: Mapping (the corrupted map is not noticed)"
  flags: {able_to_relocalize: false, consistent_map: false}
  expect: [Running, Mapping, Tracking]
- note: "8 robot explores room 2 - Table II: Mapping"
  flags: {repaired: true, consistent_map: true}
  expect: [Running, Mapping, Tracking]
- note: "9 robot re-enters room 1 - Table II: Mapping (the closure is optimized)"
  flags: {able_to_localize: true}
  expect: [Running, Mapping, LoopClosed]
- note: "10 user kidnaps robot to room 3 - Table II: Relocalization"
  flags: {able_to_track: false, able_to_localize: false}
  expect: [Running, Relocalization]
- note: "11 robot explores room 3 - Table II: Mapping (a new, disconnected map)"
  flags: {able_to_track: true}
  expect: [Running, Mapping, Tracking]
- note: "12 robot re-enters room 2 - Table II: Mapping (room 3's map joined to room 2's)"
  flags: {able_to_relocalize: true}
  expect: [Running, Mapping, LoopClosed]
- note: "13 user turns robot off - Table II: N/A (stopped, nothing saved)"
  events: [interrupt]
  expect: [Stopped]
