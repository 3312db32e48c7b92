<mujoco model="gantry">
    <!-- A Cartesian x/y/z + yaw pharmacy picker. Position servos (kp, kv set per joint) are driven at C speed by
         writing ctrl and calling mj_step(nstep=N); robosuite's per-substep Python controllers are not used.
         Carriages are gravity-compensated, as a real gantry's z axis is by its brake/counterweight. -->
    <actuator>
        <position name="act_x" joint="joint_x" kp="3000" kv="150" ctrlrange="-0.40 0.40" forcerange="-400 400"/>
        <position name="act_y" joint="joint_y" kp="3000" kv="150" ctrlrange="-0.40 0.40" forcerange="-400 400"/>
        <position name="act_z" joint="joint_z" kp="3000" kv="150" ctrlrange="0.0 0.55" forcerange="-400 400"/>
        <position name="act_yaw" joint="joint_yaw" kp="40" kv="2" ctrlrange="-3.2 3.2" forcerange="-20 20"/>
    </actuator>
    <worldbody>
        <body name="base" pos="0 0 0">
            <inertial pos="0 0 0" mass="5" diaginertia="0.1 0.1 0.1"/>
            <body name="carriage_x" pos="0 0 0" gravcomp="1">
                <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
                <joint name="joint_x" type="slide" axis="1 0 0" range="-0.40 0.40" armature="0.05" damping="0"
                       frictionloss="0"/>
                <body name="carriage_y" pos="0 0 0" gravcomp="1">
                    <inertial pos="0 0 0" mass="0.6" diaginertia="0.005 0.005 0.005"/>
                    <joint name="joint_y" type="slide" axis="0 1 0" range="-0.40 0.40" armature="0.05" damping="0"
                           frictionloss="0"/>
                    <body name="carriage_z" pos="0 0 0" gravcomp="1">
                        <inertial pos="0 0 0" mass="0.4" diaginertia="0.002 0.002 0.002"/>
                        <joint name="joint_z" type="slide" axis="0 0 1" range="0.0 0.55" armature="0.05"
                               damping="0" frictionloss="0"/>
                        <geom name="z_column_visual" type="box" size="0.012 0.012 0.12" pos="0 0 0.12"
                              contype="0" conaffinity="0" group="1" rgba="0.75 0.75 0.78 1"/>
                        <body name="carriage_yaw" pos="0 0 0" gravcomp="1">
                            <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                            <joint name="joint_yaw" type="hinge" axis="0 0 1" range="-3.2 3.2" armature="0.001"
                                   damping="0" frictionloss="0"/>
                            <body name="right_hand" pos="0 0 0" quat="0 1 0 0" gravcomp="1">
                                <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                                <site name="right_center" pos="0 0 0" size="0.004" rgba="0 0 1 0" group="5"/>
                            </body>
                        </body>
                    </body>
                </body>
            </body>
        </body>
    </worldbody>
</mujoco>
