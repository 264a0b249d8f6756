# A batch of K consecutive environment steps from one sim node.
# Flat row-major float32 arrays (not per-transition sub-messages): one copy in, one
# np.frombuffer out. Actions are normalised to [-1, 1]; the env wrapper scales them.
std_msgs/Header header
string env_id              # Gymnasium id, e.g. Hopper-v5
string sim_id              # which sim node produced these steps (its node name)
uint32 obs_dim
uint32 act_dim
uint32 count               # K, the number of steps in this message
uint64 policy_version      # version of the policy that acted (0 = random warm-up)
uint64[] episode_id        # (K) episode counter of the sim node
uint32[] step_index        # (K) step within the episode
float32[] obs              # (K * obs_dim)
float32[] action           # (K * act_dim)
float32[] reward           # (K)
float32[] next_obs         # (K * obs_dim)
uint8[] terminated         # (K) 1 = true terminal state: no bootstrap
uint8[] truncated          # (K) 1 = time limit: the target still bootstraps
# Delivery (appended, so the layout above stays readable by older decoders):
string run_id              # the run these steps belong to; consumers reject other runs'
uint64 seq                 # index of this message's first step in the sim's stream (0, 1, ...)
uint64 sim_epoch           # changes each time the sim process starts
uint64 declared_lost       # steps before seq the sim could not send (counted lost, ERROR)
float32[] log_prob         # (K or 0) log-probability of each action under the acting policy
string auth_sender         # node that signed this message ('' = unsigned; rpe_core.transport.auth)
uint64 auth_epoch          # the signer's process epoch
uint64 auth_seq            # increases with every message the signer sends
uint8[] mac                # keyed BLAKE2b of the run, the type and every field but this one
uint32 checksum            # CRC-32 of the serialized message before this field (0 = none)
