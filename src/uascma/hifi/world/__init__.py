"""The world the vehicle flies in: the city map, the flight planner, the landing sites, the data.

- :mod:`~uascma.hifi.world.city` buildings in a local metric frame, geofences, rasters;
- :mod:`~uascma.hifi.world.planner` 3-D graph search, shortcutting and smoothing of paths;
- :mod:`~uascma.hifi.world.landing_sites` emergency landing sites behind one interface;
- ``data/`` the packaged OpenStreetMap extract (ODbL) and the landing-site files, with sources.
"""
