<!--
  lwr_arm.xml: a 7-joint light-weight arm, the KUKA LWR 4 (the KUKA-built DLR LWR-III), for
  the MuJoCo plant of haptic_settle's joint driver (plant_model: mujoco, docs/mujoco.md).

  Sources (P: published, A: assumed here):
  P  Kinematics: the LWR 4 Denavit-Hartenberg frames of C. Gaz, F. Flacco, A. De Luca,
     "Identifying the dynamic model used by the KUKA LWR: a reverse engineering approach",
     ICRA 2014: alpha = (pi/2, -pi/2, -pi/2, pi/2, pi/2, -pi/2, 0), d3 = 0.4 m, d5 = 0.39 m,
     d7 = 0.078 m (flange), all a_i = 0; frame 0 on the axis of joint 2, 0.3105 m above the
     robot's mounting flange.  Body `linkI` below is DH frame I (it moves with joint I), so
     joint I sits at the origin of frame I-1: pos = -d_I (0, sin alpha_I, cos alpha_I), axis
     (0, sin alpha_I, cos alpha_I).
  P  Link masses and centres of mass (in DH frame I, m): C. Gaz, F. Flacco, A. De Luca,
     "Extracting feasible robot parameters from dynamic coefficients using nonlinear
     optimization methods", ICRA 2016: the link parameters recovered from the dynamic
     coefficients the LWR's own controller uses (identified in the 2014 paper), as
     transcribed in FloBaRoID (github.com/kjyv/FloBaRoID, model/kuka_lwr4_gaz.urdf).
     They are copied digit for digit.
  P/A Link inertia tensors about the centre of mass: the same source's tensors (in the
     comment of each link) are not all physically consistent (links 1, 5, 6, 7 are not
     positive definite, links 1, 2, 3, 5, 6, 7 break the triangle inequality A + B >= C;
     the feasibility constraints of the 2016 paper bound the entries, some sit on their
     bounds 0, 0.01, 0.05).  A: each tensor below is the nearest consistent one with the
     published principal axes: principal moments raised to at least 1e-5 kg m^2, then,
     where the largest exceeds the sum of the other two, all three moved equally onto
     that plane (the nearest point in the Frobenius norm) and 1e-7 kg m^2 inside it.
     Link 4's tensor is the published one.  Only links 5-7 move with joint 5.
  P  Joint ranges: the KUKA LWR 4+ specification (A1, A3, A5, A7 +-170 deg; A2, A4, A6
     +-120 deg).
  A  Armature (the rotor inertia reflected through the 160:1 harmonic drive, kg m^2):
     0.17 for every joint.  Joint 5's value is chosen so that joint 5 sees the paper's
     I = 0.19 kg m^2 (Hulin, Sect. VI.B, estimated on the robot by conservation of
     momentum): M_55 + armature = 0.02162 + 0.17 = 0.19162 kg m^2 in the keyframe
     `braked` (mj_fullM; test/test_lwr_arm.py checks it).  The others are braked in every
     packaged configuration; their value is a placeholder (the DLR joints use three motor
     sizes, so the proximal ones are heavier), not data.
  A  Damping 0 and frictionloss 0 on every joint: the base file is the rigid arm; the
     plant's coulomb_friction parameter sets the active joint's frictionloss.  The dry
     friction's solver parameters make it hold as a harmonic drive's static friction does:
     solreffriction time constant 2 ms (2 periods, the least MuJoCo keeps) and the impedance
     0.9999 (MuJoCo's largest), so that under a torque below the friction the joint creeps
     by 1e-6 of its free motion and above it slides under the difference to 1e-14
     (test/test_mujoco_joint.py); MuJoCo's default (20 ms, 0.9 .. 0.95) lets a joint held
     by the wall's spring creep back to the final value within a trial (a viscous 180
     Nms/rad at joint 5, not static friction).
  A  Keyframe `braked`: the configuration of the paper's experiment is not published
     (Sect. VI: joint 5 of the left arm of HUG, all other joints braked).  Here: upper arm
     45 deg forward (q2 = pi/4), forearm horizontal (q4 = -pi/4), wrist bent 90 deg
     (q6 = pi/2), so that joint 5's axis is horizontal and gravity acts on it (the plant
     compensates it, as the LWR's controller does) and M_55 + armature is the paper's.
  The geoms are for viewing only (no contacts, no mass: the inertials are explicit).
-->
<mujoco model="lwr_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>
  <default>
    <joint type="hinge" damping="0" frictionloss="0" armature="0.17" solreffriction="0.002 1"
           solimpfriction="0.9999 0.9999 0.001 0.5 2"/>
    <geom type="capsule" size="0.05" contype="0" conaffinity="0" mass="0"
          rgba="1 0.49 0 1"/>
  </default>
  <worldbody>
    <geom name="pedestal" type="cylinder" size="0.07 0.155" pos="0 0 0.155"
          rgba="0.3 0.3 0.3 1"/>
    <body name="base" pos="0 0 0.3105">
      <body name="link1" pos="0 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
        <joint name="joint1" pos="0 0 0" axis="0 1 0" range="-2.9670597283903604 2.9670597283903604"/>
        <!-- published inertia: 0.01 0.0018932828 0.01, xy 0.01 xz 0.01 yz 0.01 -->
        <inertial mass="4.1948152162" pos="-0.0216387515 0.01 -0.0376881829"
                  fullinertia="0.01280858182 0.01138080878 0.01280858182 0.002754108711 0.003559013716 0.002754108711"/>
        <geom type="sphere" size="0.06"/>
        <body name="link2" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
          <joint name="joint2" pos="0 0 0" axis="0 -1 0" range="-2.0943951023931953 2.0943951023931953"/>
          <!-- published inertia: 0.0474108647 0.05 0.001601901, xy -0.00000621 xz 0.0001166457 yz -0.0009141575 -->
          <inertial mass="4.2996847737" pos="0.0003284751 -0.0041132249 0.0823647642"
                    fullinertia="0.04775156095 0.0496595468 0.001942361302 -4.011272484e-06 0.0001166041675 -0.0009012909119"/>
          <geom type="sphere" size="0.06"/>
          <body name="link3" pos="0 0 0.4" quat="0.7071067811865476 -0.7071067811865476 0 0">
            <joint name="joint3" pos="0 0.4 0" axis="0 -1 0" range="-2.9670597283903604 2.9670597283903604"/>
            <!-- published inertia: 0.0469510749 0.0008344566 0.05, xy -0.000271431 xz 4.09e-8 yz -0.000577228 -->
            <inertial mass="3.658530333" pos="0.0002593328 0.1137431845 -0.000100257"
                      fullinertia="0.04769384902 0.001577027494 0.04925743076 -0.000271412567 -1.52857471e-06 -0.0005597830495"/>
            <geom fromto="0 0.4 0 0 0 0"/>
            <body name="link4" pos="0 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
              <joint name="joint4" pos="0 0 0" axis="0 1 0" range="-2.0943951023931953 2.0943951023931953"/>
              <inertial mass="2.3846673548" pos="-0.0014648843 -0.0000461 0.148580959"
                        fullinertia="0.0124233226 0.0072708907 0.0099884782 0.000000225 -0.0005187982 -0.0005484476"/>
              <geom type="sphere" size="0.06"/>
              <body name="link5" pos="0 0 0.39" quat="0.7071067811865476 0.7071067811865476 0 0">
                <joint name="joint5" pos="0 -0.39 0" axis="0 1 0" range="-2.9670597283903604 2.9670597283903604"/>
                <!-- published inertia: 0.006322648 0.0012020203 0.0070806218, xy -0.0002163196 xz 0.00000652 yz -0.005 -->
                <inertial mass="1.7035567183" pos="-0.0003791484 -0.0553526131 -0.0101255137"
                          fullinertia="0.007525103035 0.003071683542 0.006885313208 -0.0001454195574 -3.951688378e-05 -0.00324203842"/>
                <geom fromto="0 -0.39 0 0 0 0"/>
                <body name="link6" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
                  <joint name="joint6" pos="0 0 0" axis="0 -1 0" range="-2.0943951023931953 2.0943951023931953"/>
                  <!-- published inertia: 0.0005278646 0 0.0034899625, xy 0.0000483 xz -0.0000375 yz -0.0010605344 -->
                  <inertial mass="0.4000713156" pos="0.0020739022 0.0586184696 -0.044799983"
                            fullinertia="0.001611062874 0.001211136213 0.002587325603 2.641835603e-05 -9.7174496e-06 -0.0004180488625"/>
                  <geom type="sphere" size="0.06" rgba="0.7 0.7 0.7 1"/>
                  <body name="link7" pos="0 0 0.078">
                    <joint name="joint7" pos="0 0 -0.078" axis="0 0 1" range="-2.9670597283903604 2.9670597283903604"/>
                    <!-- published inertia: 0 0.0000323 0.0001187527, xy -0.000000577 xz 0 yz 0 -->
                    <inertial mass="0.6501439811" pos="-0.0004601303 0.0014789221 0.0715608282"
                              fullinertia="3.558791136e-05 5.788399001e-05 9.317190137e-05 -3.982921789e-07 0 0"/>
                    <geom fromto="0 0 -0.078 0 0 0" size="0.04" rgba="0.3 0.3 0.3 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <keyframe>
    <key name="braked" qpos="0 0.7853981633974483 0 -0.7853981633974483 0 1.5707963267948966 0"/>
  </keyframe>
</mujoco>
