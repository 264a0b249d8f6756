# Published by the replay node whenever its counters move: the rate limiter's state.
# A sim node may send a transition while inserts + (its own transitions in flight)
# < allowed_inserts; the learner may sample while sampling_allowed is true.
# (Reverb's SampleToInsertRatio: min_size_to_sample, samples_per_insert, error_buffer.)
std_msgs/Header header
uint64 inserts             # transitions stored so far
uint64 allowed_inserts     # stored transitions the limiter allows before sims must wait
uint64 batches_served
bool sampling_allowed
float32 samples_per_insert # target: batches per inserted transition (1 = paper)
# Per-sim receipt counts, so each sim knows how many of its own messages are still in
# flight: sim_inserts[i] transitions received so far from sim_ids[i].
string[] sim_ids
uint64[] sim_inserts
# Delivery: every consumer of transitions (replay, recorder) publishes its receipts; a sim
# keeps at most a window of steps unreceived by any of them, and retains every step not
# yet durable at all of them, to resend from sim_inserts[i] after a gap or a restart.
string run_id
string source              # replay | recorder
uint64 epoch               # changes each time the publishing process starts
uint64[] sim_durable       # steps of sim_ids[i] that survive a crash of this consumer
string auth_sender         # node that signed this message ('' = unsigned; rpe_core.transport.auth)
uint64 auth_epoch          # the signer's process epoch
uint64 auth_seq            # increases with every message the signer sends
uint8[] mac                # keyed BLAKE2b of the run, the type and every field but this one
