# One finished training episode of a sim node.
std_msgs/Header header
string env_id
string sim_id
uint64 episode_id
float32 episode_return
uint32 length
uint64 env_steps           # total steps of this sim node so far
uint64 policy_version
bool terminated
