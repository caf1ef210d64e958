# Table II step 14: "User turns robot on" in a corner of room 2, after step 13 saved the map.
# A new run: Init loads the atlas (map_store.load on entry), initializes, and the tracker works
# at once, so one measurement takes Init -> Idle -> Core (M&R); the Relocalize region then finds
# room 2 and the Mapping region enters Localized.
- note: "14 user turns robot on: Init, Core (M&R)"
  flags: {initialized: true, able_to_track: true}
  expect: [Interruptible, Core, MappingRegion, Mapping, RelocalizeRegion, Relocalize]
- note: "14 (cont.) relocalized in the loaded map: Localized"
  flags: {able_to_relocalize: true}
  expect: [Interruptible, Core, MappingRegion, Localized, RelocalizeRegion, Relocalize]
