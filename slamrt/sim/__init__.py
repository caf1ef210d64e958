"""The 2D/3D simulator: worlds, sensors, scenarios. Produces sensor data and world events only.

- :mod:`~slamrt.sim.yamlio`: YAML with line numbers (every error names ``file:line``);
- :mod:`~slamrt.sim.world`: the world format (walls, places, regions) and its checks;
- :mod:`~slamrt.sim.geometry`: vectorized ray/segment geometry;
- :mod:`~slamrt.sim.sensors`: 2D laser, multi-ring 3D LiDAR, wheel odometry;
- :mod:`~slamrt.sim.scenario`: the scenario format (robot, sensors, labelled steps, events);
- :mod:`~slamrt.sim.simulate`: runs a scenario into sessions of frames;
- :mod:`~slamrt.sim.randomize`: random variants of a scenario for sweeps;
- :mod:`~slamrt.sim.dataset` and :mod:`~slamrt.sim.reader`: the dataset folders and the ``sim``
  data source that reads them (ground truth and events stay in separate files).

Built-in worlds and scenarios are in ``worlds/``: ``flat`` with ``case_study`` (Fig. 9,
Table II) and ``building`` with ``kidnap`` (Fig. 10).
"""
