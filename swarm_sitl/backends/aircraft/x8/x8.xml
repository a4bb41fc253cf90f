<?xml version="1.0"?>
<!--
  x8: a Skywalker X8-class flying wing (3.4 kg, 2.1 m span) for the swarm SITL's jsbsim backend.

  Authored for this project (MIT, see LICENSE at the repository root); no file of another
  model was copied. Sources of the numbers:
  * Aerodynamic coefficients: K. Gryte, R. Hann, M. Alam, J. Rohac, T. A. Johansen,
    T. I. Fossen, "Aerodynamic modeling of the Skywalker X8 Fixed-Wing Unmanned Aerial
    Vehicle", ICUAS 2018, Dallas, with the corrections its authors publish beside the model
    (github.com/krisgry/x8, README: C_m_0 = 0.0227, C_m_alpha = -0.4629, C_m_delta_e = -0.2292,
    C_n_r multiplied by 6, C_l_0 = C_n_0 = C_Y_0 = 0). The other values were written down
    by hand from the published parameter set and have NOT been checked here against the
    paper's tables or x8_param.mat: verify them before relying on this model.
  * Mass and inertia: 3.364 kg; Ixx 0.340, Iyy 0.165, Izz 0.400, Ixz 0.031 kg m^2, the
    measured X8 values used with the same aerodynamic model in the fcat package (NTNU).
  Authored here, not from the sources (the X8 has neither):
  * Post-stall: the linear lift of the paper holds to alpha = 12 deg (C_L = 0.93), then lift
    falls off; drag keeps the paper's quadratic in alpha and rises further past stall.
  * Winglet rudders (C_n_delta_r = 0.04 /rad, side force neglected) so that the firmware's
    turn-coordination loop has a surface to drive.
  * Propulsion: an electric motor and propeller as a body-x force
    T = 30 N * throttle_lagged * (1 - V / 30 m/s), motor time constant 0.1 s (a simple
    linear propeller line like the Beard & McLain Small Unmanned Aircraft model's).
  * Servos: first-order lag 0.05 s, rate 20 full-scale/s; deflection limits aileron and
    elevator 0.35 rad, rudder 0.35 rad. Aileron and elevator are separate channels here
    (the real X8 mixes them into elevons).
  Sign conventions: positive aileron rolls right, positive elevator pitches nose down,
  positive rudder yaws nose right.
-->
<fdm_config name="x8" version="2.0" release="ALPHA">
  <fileheader>
    <author>swarm-sitl project</author>
    <filecreationdate>2026-12-14</filecreationdate>
    <description>Skywalker X8-class flying wing, coefficients of Gryte et al. 2018</description>
    <license licenseName="MIT" licenseURL="https://opensource.org/licenses/MIT"/>
    <reference refID="Gryte2018" author="Gryte, Hann, Alam, Rohac, Johansen, Fossen"
               title="Aerodynamic modeling of the Skywalker X8 Fixed-Wing UAV" date="2018"/>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.75 </wingarea>
    <wingspan unit="M"> 2.1 </wingspan>
    <chord unit="M"> 0.3571 </chord>
    <htailarea unit="M2"> 0 </htailarea>
    <htailarm unit="M"> 0 </htailarm>
    <vtailarea unit="M2"> 0 </vtailarea>
    <vtailarm unit="M"> 0 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.340 </ixx>
    <iyy unit="KG*M2"> 0.165 </iyy>
    <izz unit="KG*M2"> 0.400 </izz>
    <ixz unit="KG*M2"> 0.031 </ixz>
    <emptywt unit="KG"> 3.364 </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <!-- JSBSim needs ground contacts; the swarm flies airborne only, so these are skids
       under the nose and the wing tips that never touch in a run -->
  <ground_reactions>
    <contact type="STRUCTURE" name="NOSE">
      <location unit="M"> <x> 0.3 </x> <y> 0 </y> <z> -0.1 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_TIP">
      <location unit="M"> <x> -0.2 </x> <y> -1.05 </y> <z> -0.1 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_TIP">
      <location unit="M"> <x> -0.2 </x> <y> 1.05 </y> <z> -0.1 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>
  </ground_reactions>

  <external_reactions>
    <force name="thrust" frame="BODY" unit="LBS">
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

  <flight_control name="x8">
    <!-- no JSBSim engine, so the throttle command is this model's own property -->
    <property value="0"> fcs/motor-cmd-norm </property>
    <channel name="servos">
      <actuator name="fcs/aileron-act-norm">
        <input>fcs/aileron-cmd-norm</input>
        <lag> 20 </lag>
        <rate_limit> 20 </rate_limit>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </actuator>
      <pure_gain name="fcs/aileron-pos-rad">
        <input>fcs/aileron-act-norm</input>
        <gain> 0.35 </gain>
      </pure_gain>
      <actuator name="fcs/elevator-act-norm">
        <input>fcs/elevator-cmd-norm</input>
        <lag> 20 </lag>
        <rate_limit> 20 </rate_limit>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </actuator>
      <pure_gain name="fcs/elevator-pos-rad">
        <input>fcs/elevator-act-norm</input>
        <gain> 0.35 </gain>
      </pure_gain>
      <actuator name="fcs/rudder-act-norm">
        <input>fcs/rudder-cmd-norm</input>
        <lag> 20 </lag>
        <rate_limit> 20 </rate_limit>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </actuator>
      <pure_gain name="fcs/rudder-pos-rad">
        <input>fcs/rudder-act-norm</input>
        <gain> 0.35 </gain>
      </pure_gain>
    </channel>
    <channel name="motor">
      <lag_filter name="fcs/throttle-lag">
        <input>fcs/motor-cmd-norm</input>
        <c1> 10 </c1>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </lag_filter>
      <fcs_function name="fcs/thrust-lbs">
        <function>
          <product>
            <property>fcs/throttle-lag</property>
            <value> 6.7443 </value> <!-- 30 N static -->
            <max>
              <value> 0 </value>
              <difference>
                <value> 1 </value>
                <quotient>
                  <property>velocities/vt-fps</property>
                  <value> 98.425 </value> <!-- 30 m/s: no thrust beyond -->
                </quotient>
              </difference>
            </max>
          </product>
        </function>
        <output>external_reactions/thrust/magnitude</output>
      </fcs_function>
    </channel>
  </flight_control>

  <aerodynamics>
    <axis name="LIFT">
      <function name="aero/force/lift_alpha">
        <description>C_L(alpha): C_L_0 0.0867 + C_L_alpha 4.02 alpha to 12 deg, then stall</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <table>
            <independentVar>aero/alpha-rad</independentVar>
            <tableData>
              -1.00  -0.60
              -0.30  -0.80
              -0.20  -0.7173
               0.00   0.0867
               0.2094  0.9285
               0.26   0.85
               0.35   0.72
               0.52   0.65
               1.00   0.40
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/lift_q">
        <description>C_L_q 3.87 per c/(2V) q</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/ci2vel</property>
          <property>velocities/q-aero-rad_sec</property>
          <value> 3.87 </value>
        </product>
      </function>
      <function name="aero/force/lift_de">
        <description>C_L_delta_e 0.278</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>fcs/elevator-pos-rad</property>
          <value> 0.278 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/drag_alpha">
        <description>C_D_0 0.0197 + 0.0791 alpha + 1.06 alpha^2, more past stall</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <table>
            <independentVar>aero/alpha-rad</independentVar>
            <tableData>
              -1.00  1.20
              -0.30  0.1014
              -0.20  0.0463
              -0.10  0.0224
               0.00  0.0197
               0.10  0.0382
               0.20  0.0779
               0.30  0.1591
               0.40  0.2616
               0.60  0.55
               1.00  1.20
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/drag_beta">
        <description>C_D_beta2 0.148 beta^2</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/beta-rad</property>
          <property>aero/beta-rad</property>
          <value> 0.148 </value>
        </product>
      </function>
      <function name="aero/force/drag_de">
        <description>C_D_delta_e 0.0633 delta_e^2</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>fcs/elevator-pos-rad</property>
          <property>fcs/elevator-pos-rad</property>
          <value> 0.0633 </value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side">
        <description>C_Y: beta -0.224, p -0.1172, r 0.0959 per b/(2V), delta_a 0.0433</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <sum>
            <product> <property>aero/beta-rad</property> <value> -0.224 </value> </product>
            <product> <property>aero/bi2vel</property>
                      <property>velocities/p-aero-rad_sec</property> <value> -0.1172 </value>
            </product>
            <product> <property>aero/bi2vel</property>
                      <property>velocities/r-aero-rad_sec</property> <value> 0.0959 </value>
            </product>
            <product> <property>fcs/aileron-pos-rad</property> <value> 0.0433 </value> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll">
        <description>C_l: beta -0.0849, p -0.4042, r 0.0555 per b/(2V), delta_a 0.1202</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <sum>
            <product> <property>aero/beta-rad</property> <value> -0.0849 </value> </product>
            <product> <property>aero/bi2vel</property>
                      <property>velocities/p-aero-rad_sec</property> <value> -0.4042 </value>
            </product>
            <product> <property>aero/bi2vel</property>
                      <property>velocities/r-aero-rad_sec</property> <value> 0.0555 </value>
            </product>
            <product> <property>fcs/aileron-pos-rad</property> <value> 0.1202 </value> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch">
        <description>C_m: 0.0227, alpha -0.4629, q -1.3012 per c/(2V), delta_e -0.2292</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <sum>
            <value> 0.0227 </value>
            <product> <property>aero/alpha-rad</property> <value> -0.4629 </value> </product>
            <product> <property>aero/ci2vel</property>
                      <property>velocities/q-aero-rad_sec</property> <value> -1.3012 </value>
            </product>
            <product> <property>fcs/elevator-pos-rad</property> <value> -0.2292 </value> </product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw">
        <description>C_n: beta 0.0283, p 0.0044, r -0.072 per b/(2V), delta_a -0.00339,
          delta_r 0.04 (authored)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <sum>
            <product> <property>aero/beta-rad</property> <value> 0.0283 </value> </product>
            <product> <property>aero/bi2vel</property>
                      <property>velocities/p-aero-rad_sec</property> <value> 0.0044 </value>
            </product>
            <product> <property>aero/bi2vel</property>
                      <property>velocities/r-aero-rad_sec</property> <value> -0.072 </value>
            </product>
            <product> <property>fcs/aileron-pos-rad</property> <value> -0.00339 </value> </product>
            <product> <property>fcs/rudder-pos-rad</property> <value> 0.04 </value> </product>
          </sum>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
