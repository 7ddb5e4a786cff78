<mujoco model="vsim_point_cloud">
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
    <texture type="2d" colorspace="linear" name="print_0" file="point_cloud_print_0.png"/>
    <texture type="2d" colorspace="linear" name="print_1" file="point_cloud_print_1.png"/>
    <texture type="2d" colorspace="linear" name="print_2" file="point_cloud_print_2.png"/>
    <texture type="2d" colorspace="linear" name="print_3" file="point_cloud_print_3.png"/>
    <texture type="2d" colorspace="linear" name="print_4" file="point_cloud_print_4.png"/>
    <texture type="2d" colorspace="linear" name="print_5" file="point_cloud_print_5.png"/>
    <material name="backdrop" texture="backdrop" texrepeat="2 2" texuniform="true" specular="0" shininess="0"/>
    <material name="print_0" texture="print_0" specular="0" shininess="0"/>
    <material name="print_1" texture="print_1" specular="0" shininess="0"/>
    <material name="print_2" texture="print_2" specular="0" shininess="0"/>
    <material name="print_3" texture="print_3" specular="0" shininess="0"/>
    <material name="print_4" texture="print_4" specular="0" shininess="0"/>
    <material name="print_5" texture="print_5" specular="0" shininess="0"/>
    <mesh name="print_0" vertex="-0.032 -0.066 -0.05 0.032 -0.066 -0.05 0.032 -0.002 -0.05 -0.032 -0.002 -0.05 -0.032 -0.066 -0.049 0.032 -0.066 -0.049 0.032 -0.002 -0.049 -0.032 -0.002 -0.049" texcoord="0 0 1 0 1 1 0 1 0 0 0 0 0 0 0 0" face="0 2 1 0 3 2 4 5 6 4 6 7 0 1 5 0 5 4 1 2 6 1 6 5 2 3 7 2 7 6 3 0 4 3 4 7" inertia="shell"/>
    <mesh name="print_1" vertex="-0.032 0.002 -0.05 0.032 0.002 -0.05 0.032 0.066 -0.05 -0.032 0.066 -0.05 -0.032 0.002 -0.049 0.032 0.002 -0.049 0.032 0.066 -0.049 -0.032 0.066 -0.049" texcoord="0 0 1 0 1 1 0 1 0 0 0 0 0 0 0 0" face="0 2 1 0 3 2 4 5 6 4 6 7 0 1 5 0 5 4 1 2 6 1 6 5 2 3 7 2 7 6 3 0 4 3 4 7" inertia="shell"/>
    <mesh name="print_2" vertex="-0.082 -0.14 0 -0.018 -0.14 0 -0.018 -0.076 0 -0.082 -0.076 0 -0.082 -0.14 0.001 -0.018 -0.14 0.001 -0.018 -0.076 0.001 -0.082 -0.076 0.001" texcoord="0 0 1 0 1 1 0 1 0 0 0 0 0 0 0 0" face="0 2 1 0 3 2 4 5 6 4 6 7 0 1 5 0 5 4 1 2 6 1 6 5 2 3 7 2 7 6 3 0 4 3 4 7" inertia="shell"/>
    <mesh name="print_3" vertex="-0.082 0.076 0 -0.018 0.076 0 -0.018 0.14 0 -0.082 0.14 0 -0.082 0.076 0.001 -0.018 0.076 0.001 -0.018 0.14 0.001 -0.082 0.14 0.001" texcoord="0 0 1 0 1 1 0 1 0 0 0 0 0 0 0 0" face="0 2 1 0 3 2 4 5 6 4 6 7 0 1 5 0 5 4 1 2 6 1 6 5 2 3 7 2 7 6 3 0 4 3 4 7" inertia="shell"/>
    <mesh name="print_4" vertex="0.018 0.076 0 0.082 0.076 0 0.082 0.14 0 0.018 0.14 0 0.018 0.076 0.001 0.082 0.076 0.001 0.082 0.14 0.001 0.018 0.14 0.001" texcoord="0 0 1 0 1 1 0 1 0 0 0 0 0 0 0 0" face="0 2 1 0 3 2 4 5 6 4 6 7 0 1 5 0 5 4 1 2 6 1 6 5 2 3 7 2 7 6 3 0 4 3 4 7" inertia="shell"/>
    <mesh name="print_5" vertex="0.018 -0.14 0 0.082 -0.14 0 0.082 -0.076 0 0.018 -0.076 0 0.018 -0.14 0.001 0.082 -0.14 0.001 0.082 -0.076 0.001 0.018 -0.076 0.001" texcoord="0 0 1 0 1 1 0 1 0 0 0 0 0 0 0 0" face="0 2 1 0 3 2 4 5 6 4 6 7 0 1 5 0 5 4 1 2 6 1 6 5 2 3 7 2 7 6 3 0 4 3 4 7" inertia="shell"/>
  </asset>

  <worldbody>
    <geom name="backdrop" size="12 12 0.1" pos="0 0 1.5" quat="0 1 0 0" type="plane" contype="0" conaffinity="0" material="backdrop"/>
    <camera name="overview" target="target" pos="2.2 -1.6 -2.4" mode="targetbody" fovy="50"/>
    <light name="key" pos="0 0 -3" dir="0 0 1" diffuse="0.4 0.4 0.4" type="directional"/>
    <light name="fill" castshadow="false" pos="-1.5 -2 -2.5" dir="0.424264 0.565685 0.707107" cutoff="60" diffuse="0.2 0.2 0.2"/>
    <body name="target">
      <geom name="print_0" pos="0 1.80411e-16 2.63678e-16" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" material="print_0" mesh="print_0"/>
      <geom name="print_1" pos="0 -1.80411e-16 2.63678e-16" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" material="print_1" mesh="print_1"/>
      <geom name="print_2" pos="2.63678e-16 5.68989e-16 -2.71051e-18" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" material="print_2" mesh="print_2"/>
      <geom name="print_3" pos="2.63678e-16 -5.68989e-16 -2.71051e-18" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" material="print_3" mesh="print_3"/>
      <geom name="print_4" pos="-2.63678e-16 -5.68989e-16 -2.71051e-18" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" material="print_4" mesh="print_4"/>
      <geom name="print_5" pos="-2.63678e-16 5.68989e-16 -2.71051e-18" quat="1 0 0 0" type="mesh" contype="0" conaffinity="0" material="print_5" mesh="print_5"/>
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
