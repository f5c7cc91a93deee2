# What the environment reports after executing one Action.
#
# Exactly one Observation answers each valid Action. After an observation with terminal or
# truncated set, the environment starts the next episode (episode_id + 1, step 0) and waits
# for its first action.

# Gridworld observation codes: a 4-bit mask of the walls around the agent's cell after the
# move; a bit is set when there is a wall in that direction.
uint8 WALL_NORTH = 1
uint8 WALL_EAST = 2
uint8 WALL_SOUTH = 4
uint8 WALL_WEST = 8

# stamp: simulation time of the step; frame_id: the id of the env node that sent it
# (DescribeEnv.env_id; agents take observations with their env's id only).
std_msgs/Header header

# Episode the answered action belonged to.
uint32 episode_id

# Step of the answered action (1-based; equals Action.step).
uint32 step

# The action index this observation answers.
int32 action

# Index of the observation, in [0, n_observations) as reported by DescribeEnv.
int32 observation

# Reward received for this step (unitless; 1.0 on reaching a gridworld's goal, else 0.0).
float64 reward

# True when the step entered a terminal state (the goal): the episode is over.
bool terminal

# True when the episode reached the step limit (max_steps) without a terminal state.
bool truncated
