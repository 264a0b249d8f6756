# New priorities for buffer slots sampled earlier, sent by the learner to the replay node.
# Priorities are final (already raised to alpha). The replay node discards a slot whose
# content was overwritten after `generation` (the buffer's insert count when sampled).
std_msgs/Header header
string strategy            # uniform | per | lap | la3p | maper | rpe
uint64 generation
int64[] indices
float32[] priorities
string run_id              # the run this belongs to; other runs' are rejected
