"""The env node and the ROS 2 adapters shared by every gdpsr node.

Interface names and QoS, parameters, the dedicated lockstep reader, CDR wire packing, visuals
and the topic tool: the only part of gdpsr_env that imports rclpy.
"""
