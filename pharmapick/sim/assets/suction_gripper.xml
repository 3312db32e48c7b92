<mujoco model="suction_gripper">
    <!-- A 20 mm vacuum suction cup. The adhesion actuator pulls the cup and whatever its pads touch together
         with up to `gain` newtons (set per instance in python); five pads spread the contact so a box does not
         tip around a single point and tell whether the cup lip seals on one flat face (see executor.py);
         margin/gap 5 mm keeps the contact alive as the cup starts to lift. -->
    <actuator>
        <adhesion name="suction" body="cup" ctrlrange="0 1" gain="10"/>
    </actuator>
    <worldbody>
        <body name="suction_base" pos="0 0 0">
            <site name="ft_frame" pos="0 0 0" size="0.005" rgba="1 0 0 0" type="sphere" group="5"/>
            <inertial pos="0 0 0.03" mass="0.05" diaginertia="2e-5 2e-5 1e-5"/>
            <geom name="stem_visual" type="cylinder" size="0.009 0.03" pos="0 0 0.03" contype="0" conaffinity="0"
                  group="1" rgba="0.3 0.3 0.32 1"/>
            <body name="cup" pos="0 0 0.062">
                <inertial pos="0 0 0" mass="0.02" diaginertia="2e-6 2e-6 2e-6"/>
                <geom name="bellows_visual" type="cylinder" size="0.010 0.002" pos="0 0 0" contype="0"
                      conaffinity="0" group="1" rgba="0.1 0.1 0.1 1"/>
                <geom name="pad_c" type="sphere" size="0.003" pos="0 0 -0.001" group="0" margin="0.005"
                      gap="0.005" friction="1.5 0.02 0.001" priority="1" solref="0.005 1" rgba="0.1 0.1 0.1 1"/>
                <geom name="pad_px" type="sphere" size="0.003" pos="0.007 0 -0.001" group="0" margin="0.005"
                      gap="0.005" friction="1.5 0.02 0.001" priority="1" solref="0.005 1" rgba="0.1 0.1 0.1 1"/>
                <geom name="pad_nx" type="sphere" size="0.003" pos="-0.007 0 -0.001" group="0" margin="0.005"
                      gap="0.005" friction="1.5 0.02 0.001" priority="1" solref="0.005 1" rgba="0.1 0.1 0.1 1"/>
                <geom name="pad_py" type="sphere" size="0.003" pos="0 0.007 -0.001" group="0" margin="0.005"
                      gap="0.005" friction="1.5 0.02 0.001" priority="1" solref="0.005 1" rgba="0.1 0.1 0.1 1"/>
                <geom name="pad_ny" type="sphere" size="0.003" pos="0 -0.007 -0.001" group="0" margin="0.005"
                      gap="0.005" friction="1.5 0.02 0.001" priority="1" solref="0.005 1" rgba="0.1 0.1 0.1 1"/>
                <site name="touch_site" type="box" size="0.018 0.018 0.008" pos="0 0 0.002" rgba="0 1 0 0"
                      group="5"/>
            </body>
            <body name="eef" pos="0 0 0.064" quat="1 0 0 0">
                <site name="grip_site" pos="0 0 0" size="0.004" rgba="1 0 0 0" type="sphere" group="5"/>
                <site name="grip_site_cylinder" pos="0 0 0" size="0.002 0.01" rgba="0 1 0 0" type="cylinder"
                      group="5"/>
            </body>
        </body>
    </worldbody>
    <sensor>
        <force name="force_ee" site="ft_frame"/>
        <torque name="torque_ee" site="ft_frame"/>
        <touch name="suction_touch" site="touch_site"/>
    </sensor>
</mujoco>
