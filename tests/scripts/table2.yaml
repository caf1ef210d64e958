# The paper's Table II (Colosi et al. 2019, section VI-A), last column, as a dry run of
# statecharts/slam.scxml with the fake components: each step sets the flags the real components
# would report in that situation (DESIGN.md section 7), then delivers one measurement.
# Step 14 (power on again from the saved map) is a new run: see table2_poweron.yaml.
- note: "0 user turns robot on: Init, Idle"
  flags: {initialized: true}
  expect: [Interruptible, Idle]
- note: "1 robot explores room 1: Mapping"
  flags: {able_to_track: true}
  expect: [Interruptible, Core, MappingRegion, Mapping, RelocalizeRegion, Relocalize]
- note: "2 robot drives to corridor (known area): Localized"
  flags: {able_to_localize: true}
  expect: [Interruptible, Core, MappingRegion, Localized, RelocalizeRegion, Relocalize]
- note: "3 robot explores corridor: Mapping"
  flags: {able_to_localize: false}
  expect: [Interruptible, Core, MappingRegion, Mapping, RelocalizeRegion, Relocalize]
- note: "4 robot enters dark area, tracking fails: Idle"
  flags: {able_to_track: false}
  expect: [Interruptible, Idle]
- note: "5 robot exits dark area: Core (M&R)"
  flags: {able_to_track: true}
  expect: [Interruptible, Core, MappingRegion, Mapping, RelocalizeRegion, Relocalize]
- note: "6 keeps moving, relocalizes by perceptual aliasing: Localized"
  flags: {able_to_relocalize: true}
  expect: [Interruptible, Core, MappingRegion, Localized, RelocalizeRegion, Relocalize]
- note: "7 robot enters room 2, map disagrees: Corrupted Map"
  flags: {able_to_relocalize: false, consistent_map: false}
  expect: [Interruptible, CorruptedMap, RepairCheck]
- note: "8 robot explores room 2, repair succeeds: Idle, Core (M&R)"
  flags: {repaired: true, consistent_map: true}
  expect: [Interruptible, Core, MappingRegion, Mapping, RelocalizeRegion, Relocalize]
- note: "9 robot re-enters room 1, valid pool: Localized"
  flags: {able_to_localize: true}
  expect: [Interruptible, Core, MappingRegion, Localized, RelocalizeRegion, Relocalize]
- note: "10 user kidnaps robot to room 3: Idle"
  flags: {able_to_track: false, able_to_localize: false}
  expect: [Interruptible, Idle]
- note: "11 robot explores room 3: Core (M&R)"
  flags: {able_to_track: true}
  expect: [Interruptible, Core, MappingRegion, Mapping, RelocalizeRegion, Relocalize]
- note: "12 robot re-enters room 2, relocalizes: Localized"
  flags: {able_to_relocalize: true}
  expect: [Interruptible, Core, MappingRegion, Localized, RelocalizeRegion, Relocalize]
- note: "13 user turns robot off: Final"
  events: [interrupt]
  expect: [Final]
