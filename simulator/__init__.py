"""The MuJoCo stand-in for the robot: its sensor and actuator servers over zenoh (``ad sim``).

It sits beside ``skills`` above the framework: it imports ``ad_arch`` and ``schemas``, never a
skill. The worlds are built from the site maps and the robot description in ``schemas``.
"""
