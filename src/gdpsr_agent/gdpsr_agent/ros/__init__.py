"""The gdpsr_agent nodes and their ROS adapters.

The agent node, the policy runner and what they share; with the ROS clients of ``tools``,
the only code of the package that imports rclpy. See the package docstring for the layers.
"""
