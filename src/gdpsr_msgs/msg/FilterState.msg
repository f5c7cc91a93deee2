# The agent's predictive state at one step of an episode, and the action it chose.
#
# Published by the agent node at every step while the topic has a subscriber (best effort, like
# sensor data): what the agent believes, what it thinks each action is worth, and what it did.

# stamp: when the state was computed; frame_id is unused (empty).
std_msgs/Header header

# Episode and 1-based step of the action chosen from this state (step 1 = first action).
uint32 episode_id
uint32 step

# TPSR state b_t after the episode's history so far (length = model rank k; empty before the
# first model is learned). Unitless coordinates in the learned subspace.
float64[] state

# Q(b_t, a) for every action index a (length n_actions; empty before the first policy).
float64[] q_values

# Index of the action chosen from this state.
int32 action

# True when the action is the greedy one (argmax of q_values), false when exploring.
bool greedy

# Learning iteration whose model and policy produced this state (0 before the first model).
uint32 iteration
