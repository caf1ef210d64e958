# Table II (Colosi et al. 2019, section VI-A), ORB-SLAM2 column, as a dry run of
# statecharts/baselines/orbslam2.scxml with the fake components. Steps 0-13; step 14 (power on
# again) is a new run: poweron.yaml.
#
# The flags are those of tests/scripts/table2.yaml (the world drives them: the same flat, the
# same components), except where this chart's own actions change what a component it calls
# would report (marked "differs from table2.yaml"). Flags the chart never reads keep
# table2.yaml's values: they cannot change its states. The fake components never change a flag
# themselves, so e.g. relocalizer.reset on entering Relocalization does not clear
# able_to_relocalize here: the script does it (step 10). Whether the real components report
# these flags is for the case-study experiment to show; the assumption this script rests on is
# stated at step 6.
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
- note: "5 robot exits dark area - Table II: Relocalization (the tracker is not called)"
  flags: {able_to_track: true}
  expect: [Running, Relocalization]
# Differs from table2.yaml: no able_to_relocalize. slam.scxml is fooled here because its
# relocalizer aligns the map built since step 5 (the corridor stretch by door C) with the
# corridor by door B. This chart drops what it sees while lost, so the relocalizer has the
# current scan alone; we assume one scan of a corridor does not pass the relocalizer's
# consensus (it hardly constrains the pose along the corridor), as Table II's Relocalization
# at 6 shows the paper's ORB-SLAM2 was not fooled either.
- note: "6 keeps moving by door C (aliasing) - Table II: Relocalization"
  flags: {}
  expect: [Running, Relocalization]
- note: "7 robot enters room 2 - Table II: Relocalization (room 2 is not in the map)"
  flags: {able_to_relocalize: false, consistent_map: false}
  expect: [Running, Relocalization]
- note: "8 robot explores room 2 - Table II: Relocalization"
  flags: {repaired: true, consistent_map: true}
  expect: [Running, Relocalization]
# Differs from table2.yaml: able_to_relocalize. Room 1 is in the map, and a scan of a room
# (unlike one of a corridor) singles out a pose: the relocalizer succeeds. Then Mapping, and
# its loop validator finds the pool against room 1 (able_to_localize, as in table2.yaml).
- note: "9 robot re-enters room 1 - Table II: Mapping"
  flags: {able_to_relocalize: true, able_to_localize: true}
  expect: [Running, Mapping, LoopClosed]
# Differs from table2.yaml: able_to_relocalize false (relocalizer.reset on entering
# Relocalization clears it; the fake relocalizer does not).
- note: "10 user kidnaps robot to room 3 - Table II: Relocalization"
  flags: {able_to_track: false, able_to_localize: false, able_to_relocalize: false}
  expect: [Running, Relocalization]
- note: "11 robot explores room 3 - Table II: Relocalization (room 3 is not in the map)"
  flags: {able_to_track: true}
  expect: [Running, Relocalization]
# Differs from table2.yaml: no able_to_relocalize. Room 2 was seen only while lost (7-8),
# and dropped: it is not in the map, there is nothing to relocalize against.
- note: "12 robot re-enters room 2 - Table II: Relocalization"
  flags: {}
  expect: [Running, Relocalization]
- note: "13 user turns robot off - Table II: N/A (stopped, nothing saved)"
  events: [interrupt]
  expect: [Stopped]
