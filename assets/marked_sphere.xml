<mujoco model="vsim_marked_sphere">
  <compiler angle="radian" texturedir="textures"/>

  <option timestep="0.001" gravity="0 0 0">
    <flag constraint="disable" contact="disable"/>
  </option>

  <statistic extent="2" center="0 0 0"/>

  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.25 0.25 0.25"/>
  </visual>

  <asset>
    <texture type="skybox" colorspace="auto" name="sky" builtin="gradient" rgb1="0.62 0.68 0.74" rgb2="0.2 0.22 0.26" width="256" height="1536"/>
    <texture type="2d" colorspace="linear" name="backdrop" file="backdrop.png"/>
    <material name="backdrop" texture="backdrop" texrepeat="2 2" texuniform="true" specular="0" shininess="0"/>
    <material name="sphere" specular="0" shininess="0" rgba="0.95 0.55 0.15 1"/>
    <material name="mark" specular="0" shininess="0" rgba="0.05 0.05 0.05 1"/>
    <material name="arrow" specular="0" shininess="0" rgba="0.05 0.05 0.05 1"/>
    <mesh name="mark" vertex="-0.004 -0.0136827 -0.100005 -0.004 -0.0136827 -0.100045 -0.004 0.0136827 -0.100005 -0.004 0.0136827 -0.100045 0.004 -0.0136827 -0.100005 0.004 -0.0136827 -0.100045 0.004 0.0136827 -0.100005 0.004 0.0136827 -0.100045" inertia="shell"/>
    <mesh name="arrow" vertex="-0.008 0.0287337 -0.100005 -0.008 0.0287337 -0.100045 -0.008 0.0684137 -0.100005 -0.008 0.0684137 -0.100045 0.008 0.0287337 -0.100005 0.008 0.0287337 -0.100045 0.008 0.0684137 -0.100005 0.008 0.0684137 -0.100045" inertia="shell"/>
  </asset>

  <worldbody>
    <geom name="backdrop" size="12 12 0.1" pos="0 0 1.5" quat="0 1 0 0" type="plane" contype="0" conaffinity="0" material="backdrop"/>
    <camera name="overview" target="target" pos="2.2 -1.6 -2.4" mode="targetbody" fovy="50"/>
    <light name="key" pos="0 0 -3" dir="0 0 1" diffuse="0.4 0.4 0.4" type="directional"/>
    <light name="fill" castshadow="false" pos="-1.5 -2 -2.5" dir="0.424264 0.565685 0.707107" cutoff="60" diffuse="0.2 0.2 0.2"/>
    <body name="target">
      <geom name="sphere" size="0.1" contype="0" conaffinity="0" material="sphere"/>
      <geom name="mark" pos="0 0 5.27356e-16" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" material="mark" mesh="mark"/>
      <geom name="arrow" pos="0 -2.56739e-16 5.27356e-16" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" material="arrow" mesh="arrow"/>
    </body>
    <body name="camera">
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <joint name="camera_x" type="slide" damping="2" axis="1 0 0"/>
      <joint name="camera_y" type="slide" damping="2" axis="0 1 0"/>
      <joint name="camera_z" type="slide" damping="2"/>
      <joint name="camera_rotation" type="ball" damping="0.02"/>
      <geom name="camera_box" size="0.03 0.03 0.03" pos="0 0 -0.03" type="box" contype="0" conaffinity="0" group="3" rgba="0.2 0.2 0.25 1" mass="0"/>
      <geom name="camera_lens" size="0.018 0.015" pos="0 0 0.015" type="cylinder" contype="0" conaffinity="0" group="3" rgba="0.1 0.1 0.1 1" mass="0"/>
      <site name="wrench_site" group="3"/>
      <camera name="eye" quat="0 1 0 0" resolution="640 480" sensorsize="0.0064 0.0048" focal="0.00579411 0.00579411" principal="-5e-06 -5e-06"/>
    </body>
  </worldbody>

  <actuator>
    <general name="wrench_0" site="wrench_site" ctrllimited="false"/>
    <general name="wrench_1" site="wrench_site" ctrllimited="false" gear="0 1"/>
    <general name="wrench_2" site="wrench_site" ctrllimited="false" gear="0 0 1"/>
    <general name="wrench_3" site="wrench_site" ctrllimited="false" gear="0 0 0 1"/>
    <general name="wrench_4" site="wrench_site" ctrllimited="false" gear="0 0 0 0 1"/>
    <general name="wrench_5" site="wrench_site" ctrllimited="false" gear="0 0 0 0 0 1"/>
  </actuator>
</mujoco>
