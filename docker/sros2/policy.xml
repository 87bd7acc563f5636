<?xml version="1.0" encoding="UTF-8"?>
<!-- SROS2 access policy of the mpmpc graph (docker/sros2/make_keystore.sh): one enclave per node
     process; only the controller may publish /stabilizer/valve_command, only the plant and the
     launcher's monitor subscribe to it. Topic names are ROS names (ros2 security adds the DDS rt/
     prefix); common.xml adds logging, parameters and the sim-time clock to every profile. -->
<policy version="0.2.0"
        xmlns:xi="http://www.w3.org/2001/XInclude">
  <enclaves>
    <enclave path="/mpmpc/ship_sim">
      <profiles>
        <profile ns="/" node="ship_sim">
          <xi:include href="common.xml" parse="xml" xpointer="xpointer(/profile/*)"/>
          <topics publish="ALLOW"><topic>imu</topic><topic>ship/true_pose</topic><topic>diagnostics</topic></topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/mpmpc/predictor">
      <profiles>
        <profile ns="/" node="predictor">
          <xi:include href="common.xml" parse="xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW"><topic>imu</topic></topics>
          <topics publish="ALLOW"><topic>forecast</topic><topic>predictor/state</topic><topic>diagnostics</topic></topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/mpmpc/stabilizer_controller">
      <profiles>
        <profile ns="/" node="stabilizer_controller">
          <xi:include href="common.xml" parse="xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW"><topic>imu</topic><topic>forecast</topic><topic>hdu/leg_state</topic></topics>
          <topics publish="ALLOW"><topic>stabilizer/valve_command</topic><topic>stabilizer/leg_reference</topic><topic>diagnostics</topic></topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/mpmpc/hdu_plant">
      <profiles>
        <profile ns="/" node="hdu_plant">
          <xi:include href="common.xml" parse="xml" xpointer="xpointer(/profile/*)"/>
          <topics subscribe="ALLOW"><topic>stabilizer/valve_command</topic><topic>ship/true_pose</topic></topics>
          <topics publish="ALLOW"><topic>hdu/leg_state</topic><topic>platform/pose</topic><topic>diagnostics</topic></topics>
        </profile>
      </profiles>
    </enclave>
    <!-- The launcher's process: the graph monitor (owner of /clock in lockstep) reads every topic and
         publishes no command. A recording adds the mcap_recorder node: give it a profile like this
         one, without the clock. -->
    <enclave path="/mpmpc/launcher">
      <profiles>
        <profile ns="/" node="graph_monitor">
          <xi:include href="common.xml" parse="xml" xpointer="xpointer(/profile/*)"/>
          <topics publish="ALLOW"><topic>clock</topic></topics>
          <topics subscribe="ALLOW">
            <topic>imu</topic><topic>ship/true_pose</topic><topic>forecast</topic><topic>predictor/state</topic>
            <topic>stabilizer/valve_command</topic><topic>stabilizer/leg_reference</topic>
            <topic>hdu/leg_state</topic><topic>platform/pose</topic><topic>diagnostics</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
