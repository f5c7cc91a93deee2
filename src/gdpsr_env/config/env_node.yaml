# Default parameters of the gdpsr env node, installed as share/gdpsr_env/config/env_node.yaml:
#   ros2 run gdpsr_env env_node --ros-args --params-file <that file>
# Every parameter is declared, described and validated by the node (ros2 param describe,
# scripts/param describe /gdpsr_env NAME). The launch file reads share/gdpsr_agent/config/
# gdpsr.yaml (every node) instead; its env section holds these values but world.
/**/gdpsr_env:
  ros__parameters:
    world: gw25          # builtin (gw25, gw47, psrtoolbox52, tiger) or a .map / .pomdp path;
                         # the builtin files are installed under share/gdpsr_env/worlds
    max_steps: 11        # step limit of an episode
    success_prob: 0.8    # gridworld move success probability
    goal: [-1, -1]       # [row, col]; [-1, -1] = the map's G
    seed: 0
    visualize: false     # env/map, env/markers, env/pose for RViz/Foxglove
    publish_clock: false # be the /clock source (nodes on use_sim_time:=true)
    clock_step: 0.1      # simulated seconds per step on /clock (publish_clock)
    autostart: true      # lifecycle: configure + activate at start-up (false: unconfigured,
                         # for <node>/change_state)
