# The actor's weights, published by the learner for the sim nodes. Plain arrays, never a
# pickled object: layer i has name names[i], rank shape_ranks[i], and its dims are the
# next shape_ranks[i] entries of shape_dims; data is all layers flattened in order.
std_msgs/Header header
uint64 version             # increases with every publication
string algorithm           # td3 | sac
string env_id
uint32 obs_dim
uint32 act_dim
uint64 updates             # gradient updates done when published
string[] names
uint32[] shape_ranks
uint32[] shape_dims
float32[] data
float32 log_std_min        # SAC: the actor's log-std clamp (ignored by td3)
float32 log_std_max
string run_id              # the run this belongs to; other runs' are rejected
string auth_sender         # node that signed this message ('' = unsigned; rpe_core.transport.auth)
uint64 auth_epoch          # the signer's process epoch
uint64 auth_seq            # increases with every message the signer sends
uint8[] mac                # keyed BLAKE2b of the run, the type and every field but this one
