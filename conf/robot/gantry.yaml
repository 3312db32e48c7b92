name: gantry  # Cartesian x/y/z + yaw suction picker (fast default)
