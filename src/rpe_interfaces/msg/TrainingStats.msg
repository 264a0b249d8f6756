# Learner statistics, published every stats_period updates.
std_msgs/Header header
string algorithm
string strategy
uint64 updates
uint64 env_steps           # replay inserts seen in the last batch
uint64 policy_version
float32 critic_loss
float32 actor_loss         # NaN when no actor step happened in the period
float32 q_loss
float32 reward_loss
float32 state_loss
float32 q_mean
float32 rpe_mean           # mean |R(s,a) - r| of the sampled batch (NaN without a reward head)
float32 td_abs_mean
float32 xi2
float32 xi3
float32 entropy_alpha      # SAC temperature (NaN for TD3)
float32 updates_per_s
uint32 requests_in_flight
uint64 failed_requests     # service answers that were errors (not ready, rate limited...)
string waiting_for         # what this node waits for right now ('' = nothing)
uint64 unauthenticated_messages   # keyed run: messages without a valid MAC, ignored
