name: panda  # robosuite Panda with the suction gripper, OSC control (~5 attempts/s)
