<mujoco model="paper_2link_mounted">
  <compiler autolimits="true" angle="radian"/>
  <option timestep="0.001" gravity="0 0 -9.8000000000000007" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>
  <default>
    <default class="/"/>
  </default>
  <asset>
    <material name="link_mat" class="/" rgba="0.20000000000000001 0.45000000000000001 0.80000000000000004 1"/>
    <material name="rotor_mat" class="/" rgba="0.84999999999999998 0.40000000000000002 0.14999999999999999 1"/>
  </asset>
  <worldbody>
    <light name="light" class="/" pos="0 -3 3" dir="0 1 -1"/>
    <camera name="front" class="/" pos="0 -6 0" xyaxes="1 0 0 0 0 1" mode="fixed"/>
    <body name="link_0" pos="0 0 0">
      <joint name="link_joint_0" class="/" type="hinge" axis="0 -1 0" damping="0"/>
      <inertial pos="0 0 -1" mass="1" diaginertia="9.9999999999999998e-13 9.9999999999999998e-13 9.9999999999999998e-13"/>
      <geom name="link_geom_0" class="/" type="capsule" contype="0" conaffinity="0" size="0.040000000000000001" material="link_mat" mass="0" fromto="0 0 0 0 0 -1"/>
      <site name="tip_0" class="/" pos="0 0 -1" size="0.02"/>
      <body name="link_1" pos="0 0 -1">
        <joint name="link_joint_1" class="/" type="hinge" axis="0 -1 0" damping="0"/>
        <inertial pos="0 0 -1" mass="1" diaginertia="9.9999999999999998e-13 9.9999999999999998e-13 9.9999999999999998e-13"/>
        <geom name="link_geom_1" class="/" type="capsule" contype="0" conaffinity="0" size="0.040000000000000001" material="link_mat" mass="0" fromto="0 0 0 0 0 -1"/>
        <site name="tip_1" class="/" pos="0 0 -1" size="0.02"/>
      </body>
      <body name="rotor_1" pos="0 -0.14999999999999999 -1">
        <joint name="rotor_joint_1" class="/" type="hinge" axis="0 -1 0" damping="0.10000000000000001"/>
        <inertial pos="0 0 0" mass="0.5" diaginertia="1 1 1"/>
        <geom name="rotor_geom_1" class="/" type="cylinder" contype="0" conaffinity="0" size="0.080000000000000002" material="rotor_mat" mass="0" fromto="0 -0.029999999999999999 0 0 0.029999999999999999 0"/>
        <geom name="rotor_mark_1" class="/" type="box" contype="0" conaffinity="0" size="0.01 0.0050000000000000001 0.01" mass="0" pos="0 -0.035000000000000003 -0.059999999999999998" rgba="1 1 1 1"/>
      </body>
    </body>
    <body name="rotor_0" pos="0 -0.14999999999999999 0">
      <joint name="rotor_joint_0" class="/" type="hinge" axis="0 -1 0" damping="0.10000000000000001"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="1 1 1"/>
      <geom name="rotor_geom_0" class="/" type="cylinder" contype="0" conaffinity="0" size="0.080000000000000002" material="rotor_mat" mass="0" fromto="0 -0.029999999999999999 0 0 0.029999999999999999 0"/>
      <geom name="rotor_mark_0" class="/" type="box" contype="0" conaffinity="0" size="0.01 0.0050000000000000001 0.01" mass="0" pos="0 -0.035000000000000003 -0.059999999999999998" rgba="1 1 1 1"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="spring_0" class="/" springlength="0" stiffness="100">
      <joint joint="link_joint_0" coef="1"/>
      <joint joint="rotor_joint_0" coef="-1"/>
    </fixed>
    <fixed name="spring_1" class="/" springlength="0" stiffness="100">
      <joint joint="link_joint_1" coef="1"/>
      <joint joint="rotor_joint_1" coef="-1"/>
    </fixed>
  </tendon>
  <actuator>
    <motor name="motor_0" class="/" gear="1" joint="rotor_joint_0"/>
    <motor name="motor_1" class="/" gear="1" joint="rotor_joint_1"/>
  </actuator>
  <sensor>
    <jointpos name="q_0" joint="link_joint_0"/>
    <jointvel name="dq_0" joint="link_joint_0"/>
    <jointpos name="theta_0" joint="rotor_joint_0"/>
    <jointvel name="dtheta_0" joint="rotor_joint_0"/>
    <jointpos name="q_1" joint="link_joint_1"/>
    <jointvel name="dq_1" joint="link_joint_1"/>
    <jointpos name="theta_1" joint="rotor_joint_1"/>
    <jointvel name="dtheta_1" joint="rotor_joint_1"/>
  </sensor>
</mujoco>
