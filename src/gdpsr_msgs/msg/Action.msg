# One action chosen by an agent, sent to the environment node.
#
# The environment answers every valid Action with exactly one Observation. An action is valid
# when it names the environment's current episode, the next step of that episode and an action
# index below the environment's action count (see DescribeEnv); anything else is rejected,
# logged and counted, and changes nothing.

# stamp: when the action was chosen; frame_id: the id of the agent that sent it (an env
# serves one agent at a time, see DescribeEnv.agent_id).
std_msgs/Header header

# Episode this action belongs to. Episode ids start at 1 and grow by one per episode.
uint32 episode_id

# 1-based step index within the episode: the first action of an episode has step 1.
uint32 step

# Index of the action, in [0, n_actions) as reported by DescribeEnv
# (the gridworlds use 0 = North, 1 = East, 2 = South, 3 = West).
int32 action
