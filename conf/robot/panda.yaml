name: panda  # robosuite's Panda with the suction gripper, its joints as IK-driven position servos (~25 attempts/s)
