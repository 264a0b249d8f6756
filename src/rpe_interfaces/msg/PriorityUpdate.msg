# New priorities for buffer slots sampled earlier, sent by the learner to the replay node.
# Priorities are final (already raised to alpha). The replay node discards a slot whose
# content was overwritten after `generation` (the buffer's insert count when sampled).
std_msgs/Header header
string strategy            # uniform | per | lap | la3p | maper | rpe
uint64 generation
int64[] indices
float32[] priorities
string run_id              # the run this belongs to; other runs' are rejected
string auth_sender         # node that signed this message ('' = unsigned; rpe_core.transport.auth)
uint64 auth_epoch          # the signer's process epoch
uint64 auth_seq            # increases with every message the signer sends
uint8[] mac                # keyed BLAKE2b of the run, the type and every field but this one
