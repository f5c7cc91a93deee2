<?xml version="1.0"?>
<!--
  The gdpsr nodes: env + agent (+ the greedy policy runner with runner:=true).

    ros2 launch gdpsr_agent gdpsr.launch.xml [world:=gw47] [preset:=paper] [namespace:=/robot1]
        [runner:=true]
    scripts/launch [world:=gw47] ...      (this same file, without ros2launch)

  Every node reads params_file (one section per node name, "/**/" matching any namespace).
  world and preset are set before the file, so a params file that names them keeps them (a run's
  params file fixes its world); the installed default file names none. use_sim_time and
  autostart are set after it, on every node; with use_sim_time:=true the env is the clock
  source (publish_clock: /clock advances by its clock_step per step). Every node is a managed
  (lifecycle) node: autostart:=false starts them unconfigured, for a lifecycle manager or
  `ros2 lifecycle set /gdpsr_env configure` (<node>/change_state).
-->
<launch>
  <arg name="namespace" default="" description="Namespace of every node, e.g. /robot1."/>
  <arg name="params_file" default="$(find-pkg-share gdpsr_agent)/config/gdpsr.yaml"
       description="Params YAML of the nodes (default: the installed defaults)."/>
  <arg name="use_sim_time" default="false"
       description="Use /clock time (true) or the system clock (false) in every node."/>
  <arg name="runner" default="false"
       description="Also start the greedy policy runner (true/false)."/>
  <arg name="world" default="gw25"
       description="The env's world: gw25, gw47, psrtoolbox52, tiger, or a map / .pomdp path."/>
  <arg name="preset" default="default"
       description="The agent's learner: default (suffix model + value iteration) or paper (the paper's TPSR + FQI)."/>
  <arg name="autostart" default="true"
       description="Configure and activate every node at start-up (false: unconfigured)."/>

  <node pkg="gdpsr_env" exec="env_node" name="gdpsr_env" namespace="$(var namespace)"
        output="screen">
    <param name="world" value="$(var world)"/>
    <param from="$(var params_file)"/>
    <param name="use_sim_time" value="$(var use_sim_time)"/>
    <param name="publish_clock" value="$(var use_sim_time)"/>
    <param name="autostart" value="$(var autostart)"/>
  </node>

  <node pkg="gdpsr_agent" exec="agent_node" name="gdpsr_agent" namespace="$(var namespace)"
        output="screen">
    <param name="preset" value="$(var preset)"/>
    <param from="$(var params_file)"/>
    <param name="use_sim_time" value="$(var use_sim_time)"/>
    <param name="autostart" value="$(var autostart)"/>
  </node>

  <node pkg="gdpsr_agent" exec="policy_runner" name="gdpsr_policy_runner"
        namespace="$(var namespace)" output="screen" if="$(var runner)">
    <param from="$(var params_file)"/>
    <param name="use_sim_time" value="$(var use_sim_time)"/>
    <param name="autostart" value="$(var autostart)"/>
  </node>
</launch>
