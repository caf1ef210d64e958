# Table II step 14, "User turns robot on", for every baseline chart: a new run. None of them
# starts from the saved map: ORB-SLAM2, LDSO, ProSLAM and SRRG mapper 2D saved nothing at step
# 13, and Cartographer's mapping configuration starts a new trajectory (loading a map is its
# other, localization, configuration). So step 14 is step 0 again, with step 0's flags: the
# first scans, the initializer done, the tracker not yet aligned. Table II: Init for all five.
- note: "14 user turns robot on - Table II: Init"
  flags: {initialized: true}
  expect: [Running, Init]
